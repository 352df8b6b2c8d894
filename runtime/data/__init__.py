"""The data pipeline: mocap archives -> 22 joints at 20 fps -> captions, scripts, composites
-> a HumanML3D-layout dataset, and the loader that reads it (or real HumanML3D / KIT-ML).
"""
