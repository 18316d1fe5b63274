# Proportional prioritized replay (Schaul et al. 2016) over the same ring buffer storage:
# P(i) ~ (|TD error| + eps)^alpha from a sum tree, importance weights (N P)^-beta divided by
# the batch's largest, beta annealed from beta0 to 1 over train.frames.
kind: prioritized
capacity: 1000000
n_step: 1
alpha: 0.6
beta0: 0.4
eps: 1.0e-6
