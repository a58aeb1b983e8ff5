"""Triangulation: observations of n >= 2 views -> 3-D points [mm].

    triangulation  batched DLT, Gauss-Newton refinement, bad-view rejection (numpy)
    kernels        the reweighted triangulation from a start in compiled code
"""
