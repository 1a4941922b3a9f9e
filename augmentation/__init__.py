"""Augmentation: object shape library, contact transfer, full-body IK
(the augmentation issue builds it on processed sequences)."""
