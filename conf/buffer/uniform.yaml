# Preallocated ring buffer, sampled uniformly
kind: uniform
capacity: 1000000
n_step: 1
