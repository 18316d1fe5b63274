# Pixel networks (supplement 7): 3 conv layers of 32 filters, no pooling, then 2 fully
# connected layers of 200 units; final layers U[-3e-4, 3e-4]. The action joins the critic
# at its first fully connected layer. Batch norm goes where network.bn_scope puts it, as for
# the low-dim networks: with the preset's `actor`, after each conv layer and each hidden fully
# connected layer of the actor, and nowhere in the critic (the critic's batch norm held the
# low-dim cartpole tasks back, docs/paper.md "Readings"); not before the actor's tanh unless
# network.bn_output=true (the low-dim reading; off here: the figure's pixel runs ran without it,
# and it is not measured on pixels). The convolutions run on NHWC memory.
kind: conv
filters: 32
conv_layers: 3
hidden_sizes: [200, 200]
batch_norm: true
final_init: 3.0e-4
bn_output: false  # true: batch norm before the conv actor's tanh too
# own: the actor has its own conv encoder (the paper's), learning through dQ/da alone;
# critic: the actor's fully connected layers read the critic's conv features, detached
# (DrQ-v2's), the encoder learning from the TD loss; each update then runs the encoder once
# on s and the target's once on s' (about half the update's FLOPs: bench/pixels.py)
actor_encoder: own
