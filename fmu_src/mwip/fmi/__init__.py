"""pythonfmu adapters of the MWIP FMUs: thin facades over :mod:`mwip.core.components`."""
