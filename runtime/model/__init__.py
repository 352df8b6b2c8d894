"""The model: the two-branch denoiser, the diffusion schedule, guidance, the sampling loop,
editing masks, losses, training and checkpoints.
"""
