"""mwip-cosim: an fmpy co-simulation master for the MWIP FMUs, and the paper's scenario.

The math is in :mod:`mwip.core`; this package connects the FMUs built from it.
"""

__version__ = "0.1.0"
