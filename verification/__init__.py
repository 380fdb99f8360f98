"""Machine verdicts on the claims of Ri et al. (2014), with evidence.

Each check exercises :mod:`mwip.core`, the code the FMUs run, and computes
its own side independently: for example ``S'`` from the true plant's
acceleration (eq. 4), never by re-typing eq. (29). A claim that fails is a
finding: the report says where, with the counterexample, and the domain on
which the claim is certified.
"""

from .claims import FAILS, HOLDS, HOLDS_ON_DOMAIN, Claim
from .runner import CLAIM_IDS, verify

__all__ = ["CLAIM_IDS", "FAILS", "HOLDS", "HOLDS_ON_DOMAIN", "Claim", "verify"]
