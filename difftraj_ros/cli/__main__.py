"""``python -m difftraj_ros.cli``: the ``difftraj`` command."""

import sys

from difftraj_ros.cli import main

sys.exit(main())
