"""``python -m lexmpc.cli``: the ``lexmpc`` command."""

import sys

from .main import main

sys.exit(main())
