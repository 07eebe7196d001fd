"""The applications: the `swarm` operator CLI (main.py and one module per command group) and the
`swarmd` robot daemon (agent_main.py). They sit on top of the layers and may import all of them."""
