"""Adversarial IRL (AIRL / GCL / GAN-GCL) from recorded transitions: hyper-parameters, data, the
algorithms' trainers, one run, the learner's learn, ensembles, serving a saved net.
"""
