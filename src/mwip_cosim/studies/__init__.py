"""The studies: the paper's scenario and its step and boundary-layer studies, LQR, the sweep, the benchmark.

Each computes and returns data; :mod:`mwip_cosim.reporting` renders it.
"""
