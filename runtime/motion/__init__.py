"""The motion representation: the skeleton, quaternions, HumanML3D's 263 features, rig
rotations from positions, BVH, previews and planted feet. Needs only numpy, SciPy and torch.
"""
