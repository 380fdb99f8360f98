"""Verification of the claims of Ri et al. (2014); grows in a later issue."""
