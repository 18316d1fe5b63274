# gymnasium Pendulum-v1 (200-step episodes)
suite: gym
id: Pendulum-v1
