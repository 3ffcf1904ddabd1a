"""Vehicle models: how a commanded acceleration becomes the vehicle's motion.

The controller (law, filter, saturation) commands an acceleration a_c
(m/s^2, ground frame) for each agent. The vehicle model (``swarm.vehicle``,
one for the swarm or one per formation group) turns it into the rate of the
agent's state. The state is x (position, m), v (ground velocity, m/s: what
the agent and its neighbours sense) and s (a velocity setpoint, m/s, used by
the multirotor only). With a wind w (:mod:`swarmfield.dynamics.wind`) the air
velocity is v - w.

``point_mass`` (the thesis's)
    x' = v,  v' = a_c.

``multirotor``: an autopilot that tracks a velocity setpoint
    The command moves the setpoint, the vehicle follows it with time
    constant tau (the usual first-order model of a velocity loop):

        s' = a_c   (no growth of |s_h| beyond v_h,max, nor |s_z| beyond v_z,max)
        v' = (s - v) / tau,  the horizontal part scaled to |v'_h| <= a_h,max,
             the vertical part clipped to |v'_z| <= a_z,max.

    A step of the setpoint gives v(t) = s (1 - exp(-t / tau)) below the
    acceleration limits. The velocity loop tracks ground velocity, so a
    constant wind does not move it; gusts push it and it recovers.

``fixed_wing``: kinematic, in the air frame (v_a = v - w)
    With horizontal air speed V_h, heading unit e_h, its left normal n_h
    and climb rate v_az:

        along track   V_h' = clip(a_c.e_h, +-a_max), and no faster than
                      v_max nor slower than v_min (it cannot stop or hover);
        turn          psi' = clip(a_c.n_h / V_h, +-g tan(phi_max) / V_h)
                      (a coordinated turn at bank angle phi_max at most);
        climb         v_az' = clip(a_c.z, +-a_max), |v_az| <= climb rate.

        v_a' = V_h' e_h + psi' V_h n_h + v_az' z,  v' = v_a' (+ the wind's change).

    A turn at the rate limit is a circle of radius V_h^2 / (g tan phi_max).

The integrator can overshoot a fixed wing's speed and climb limits within
a step (by at most a_max dt); each step ends with the air velocity put back
inside them (:func:`project_envelope`). Gusts, added after, may take it out
again, as a real gust does.

Whenever a limit changes what was commanded (a clip, a scaling, a speed
bound), the agent is *limited* at that instant; the metrics count it
(:func:`swarmfield.metrics.motion.limited_count`). The multirotor's lag alone is
its dynamics, not a limit.

Each model is one file of this package, a :class:`~swarmfield.dynamics.vehicles.base.VehicleModel`
registered by name in :data:`swarmfield.registry.VEHICLES`. The built-in ones also run compiled
(:mod:`swarmfield.dynamics.vehicles.kernels`); their numpy forms are the reference.
"""
