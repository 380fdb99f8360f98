"""Our FMUs with other tools: the SSP export, fmpy's SSP master, libcosim, the three-master cross-check and the
FMI cross-check artefacts."""
