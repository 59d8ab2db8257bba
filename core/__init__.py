"""Pure core of the Intensive RL controller: no I/O, no clocks, no network.

Plants, action distributions, approximators, algorithms and the transition database live here;
the services in ``services/`` wrap them with Zenoh and MCAP. Tests drive this package in-process.
"""
