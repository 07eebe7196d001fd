"""The trial supervisor: campaign specs, trial planning and seeds, durable SQLite records,
runners (simulated swarm or real robots over Zenoh), statistics and reports.

See docs/experiments.md for the campaign spec, the definition of "established" and the results.
"""
