"""`python -m sitl_replay ...`: the same command line as the `sitl-replay` console script.

Delegates to sitl_replay.cli.main and exits with its return code.
"""

from sitl_replay.cli import main

raise SystemExit(main())
