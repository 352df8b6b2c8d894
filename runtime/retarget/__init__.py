"""Generated joints -> any rig (bpy-free): bone rotations from a rest or reference pose, root
motion, feet on the floor, the after-write checks; and which bone is which joint.
"""
