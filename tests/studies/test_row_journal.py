"""The row journal a resumable study keeps beside its output: whole rows, files of the user's
umask, and no link planted in its folder ever written through."""

from __future__ import annotations

import os
import stat

import numpy as np

from swarmfield.studies.row_journal import RowJournal
from swarmfield.studies.rows import Row


def test_a_row_is_kept_whole_with_its_array_and_read_back(tmp_path):
    journal = RowJournal(tmp_path / "out")
    key = journal.key({"law": "thesis", "level": 1})
    journal.put(key, Row(law="thesis", t_c=2.5), np.arange(6.0).reshape(2, 3))
    assert journal.get(key).to_dict() == {"law": "thesis", "t_c": 2.5}
    assert np.array_equal(journal.get_array(key), np.arange(6.0).reshape(2, 3))
    assert len(journal) == 1
    assert sorted(p.name for p in journal.folder.iterdir()) == [f"row-{key}.json", f"row-{key}.npy"]


def test_links_planted_in_the_journal_are_replaced_not_written_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    journal = RowJournal(tmp_path / "out")
    key = journal.key({"run": 0})
    journal.folder.mkdir()
    for name in (f"row-{key}.json", f"row-{key}.npy", f".row-{key}.json.tmp", f".row-{key}.npy.tmp"):
        (journal.folder / name).symlink_to(victim)
    journal.put(key, Row(run=0), np.zeros(3))
    assert victim.read_text() == "mine"
    assert not (journal.folder / f"row-{key}.json").is_symlink()
    assert journal.get(key).to_dict() == {"run": 0}


def test_the_journals_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        journal = RowJournal(tmp_path / "out")
        key = journal.key({"run": 1})
        journal.put(key, Row(run=1), np.zeros(2))
    finally:
        os.umask(old)
    for suffix in ("json", "npy"):
        assert stat.S_IMODE((journal.folder / f"row-{key}.{suffix}").stat().st_mode) == 0o640
