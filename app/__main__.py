"""`python -m app ...`: an alias of the one kneetune command line (server.cli).

The entry-point alias is the only place app/ names the server layer (tests/test_layers.py
exempts it): the commands themselves live in their layers.
"""

from server.cli import main

raise SystemExit(main())
