"""Experiments built on the library: the paper's case study and its claims, the benchmark of the MPC's
modes, and the CasADi + IPOPT reference of Algorithm 1. Nothing in the library imports them.
"""
