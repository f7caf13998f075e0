"""The ``lexmpc`` command line (lexmpc/cli/main.py)."""

from .main import main

__all__ = ["main"]
