"""One process per agent over Zenoh (``swarmfield agents``; the ``zenoh`` extra, eclipse-zenoh)."""
