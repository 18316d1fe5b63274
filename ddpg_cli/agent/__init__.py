"""The DDPG agent and its parts: networks, noise processes, replay."""
