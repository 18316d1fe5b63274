# Low-dimensional networks: 400-300 ReLU, tanh actor, action into the critic's 2nd layer.
kind: mlp
hidden_sizes: [400, 300]
batch_norm: true
final_init: 3.0e-3
