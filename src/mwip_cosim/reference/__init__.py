"""The core without FMUs: the continuous-time reference of the closed loop (scipy) and the in-process loop of the
FMUs' own code at the communication step, which the co-simulation reproduces bit for bit."""
