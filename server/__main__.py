"""`python -m server ...`: the kneetune command line with the server commands."""

from server.cli import main

raise SystemExit(main())
