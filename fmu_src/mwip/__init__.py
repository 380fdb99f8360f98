"""The MWIP math and its FMI adapters, the one source the FMUs bundle.

``mwip.core`` holds the paper's equations in plain Python (``math`` only):
the plant (eqs. 3-5), the nominal model, the nonlinear disturbance observer
(eqs. 13-18), the augmenting cubic (32)-(33), the saturation (34) and the
control law (25)-(26). ``mwip.fmi`` holds thin pythonfmu adapters over it.

The FMU builder copies this package into every FMU under a name of the model
and a hash of the sources (``mwip_<model>_<tag>``), with pythonfmu inside it
(``fmi/_pythonfmu``), so two FMUs, or an old and a rebuilt one, never share a
cached module in one process, and the host's modules are never the FMU's.
Every import inside the package is relative for that reason.
"""
