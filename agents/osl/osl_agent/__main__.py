"""`python -m osl_agent`: see osl_agent.cli."""

from osl_agent.cli import main

raise SystemExit(main())
