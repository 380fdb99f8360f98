"""Renders what the studies return: figures, Markdown and JSON reports, progress; and, for the CLI, runs a study
and writes its report (``run_paper``, ``run_bench``)."""
