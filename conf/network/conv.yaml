# Pixel networks (supplement 7): 3 conv layers of 32 filters, no pooling, then 2 fully
# connected layers of 200 units; final layers U[-3e-4, 3e-4]. The action joins the critic
# at its first fully connected layer. Batch norm goes where network.bn_scope puts it, as for
# the low-dim networks: with the preset's `actor`, after each hidden layer of the actor, and
# nowhere in the critic (the critic's batch norm held the low-dim cartpole tasks back, and the
# pixel critic too: docs/results/pixel_readings); before the actor's tanh too (bn_output, the
# low-dim reading; on pixels without it the actor saturates again). The convolutions run on
# NHWC memory. Readings chosen on development seeds 300-302 (docs/paper.md "Readings for the
# pixel networks"); the figure's pixel runs before them had bn_output=false and their own
# encoder (their stored configs say so, and resume so).
kind: conv
filters: 32
conv_layers: 3
hidden_sizes: [200, 200]
batch_norm: true
final_init: 3.0e-4
bn_output: true  # false: no batch norm before the conv actor's tanh
# critic (a departure: DrQ-v2's): the actor's fully connected layers read the critic's conv
# features, detached, the encoder learning from the TD loss; each update runs the encoder
# once on s and the target's once on s' (0.67 against 1.40 GFLOP, 1.59x the frames/s:
# bench/pixels.py); own: the actor has its own conv encoder (the paper's), learning through
# dQ/da alone
actor_encoder: critic
