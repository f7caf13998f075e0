"""Plugin problems for lexmpc: each module defines ``PLUGIN = lexmpc.problem.ProblemPlugin(...)``."""
