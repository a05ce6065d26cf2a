"""stable-baselines3 generators for the adversarial algorithms: the generator, its building
blocks, checkpoints, policy files, optimiser state and GCL's behavioural-cloning density.
"""
