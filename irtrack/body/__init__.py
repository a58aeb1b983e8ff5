"""The wing's body: F_B, its Euler angles and the wing shape.

    geometry   Euler angles of F_B (pitch, roll, yaw) and least-squares rigid fits
    bodyframe  F_B from the wing-box markers (triad or rigid fit), z1..z12 relative to a
               baseline [mm]
"""
