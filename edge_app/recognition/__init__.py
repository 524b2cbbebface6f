"""Skeleton action recognition: EigenJoints + NF/TD/CO features, block normalisation, PCA, NBNN."""
