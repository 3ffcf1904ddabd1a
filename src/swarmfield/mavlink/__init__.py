"""MAVLink: the bridge that flies a scenario's law on vehicles (``swarmfield fly``) and simulated
vehicles to fly it against (``swarmfield sim-vehicle``); the ``mavlink`` extra (pymavlink)."""
