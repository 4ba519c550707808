"""Numerics the samplers share: mean-shift segmentation, k-centre clustering, strata (prune, split, merge)."""
