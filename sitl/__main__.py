"""`python -m sitl`: the same launcher as `ddsmc sitl` (see sitl/cli.py)."""

from sitl.cli import main

raise SystemExit(main())
