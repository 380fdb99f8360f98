"""mwip-cosim: an fmpy co-simulation master for the MWIP FMUs, and the paper's scenario.

The math is in :mod:`mwip.core`; this package connects the FMUs built from it.
"""

__version__ = "0.1.0"

try:
    # Import the installed pythonfmu before any FMU runs in this process: a pythonfmu FMU puts its
    # bundled copy (without the builder's binaries) on sys.path, and the first import wins.
    import pythonfmu  # noqa: F401
except ImportError:  # reported by build_fmus, which needs it
    pass
