"""`python -m server ...`: the one kneetune command line (server.cli)."""

from server.cli import main

raise SystemExit(main())
