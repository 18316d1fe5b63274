"""ddpg: a Hydra command-line experiment runner for DDPG and its ablations."""

__version__ = "0.1.0"
