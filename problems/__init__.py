"""The problem plugins shipped with lexmpc, installed as ``lexmpc.problems``.

Each module defines ``PLUGIN = lexmpc.ProblemPlugin(...)`` (lexmpc/plugins/discovery.py finds them);
importing one is cheap and loads no robot file.
"""
