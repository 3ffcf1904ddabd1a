"""Questions over many runs: study files and their execution, sweeps, maps, tuning, falsification,
r_min, the law comparison and degradation.

May import the view, the engine and everything below; the benchmarks, the reproduction and the CLI
import a study.
"""
