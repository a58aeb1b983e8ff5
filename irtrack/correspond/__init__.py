"""Correspondence: which 2-D observations of different cameras are one 3-D point.

    search              correspond: epipolar pairs grown to every supporting view,
                        accepted greedily and uniquely (acquisition); its numpy reference
    search_kernels      the compiled passes of that search (pair candidates, growth, merge)
    predictions         match_predictions / claim_predictions: predicted markers claim
                        their nearest observation inside a gate (tracking)
    prediction_kernels  the compiled claims (claim_nearest, gather_claims)
"""
