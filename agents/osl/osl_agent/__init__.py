"""OSL device agent: the Open Source Leg knee behind kneetune's device protocol v1.

A separate program with its own virtual environment (opensourceleg pins numpy < 2); it never
imports kneetune. docs/dev/osl-agent.md covers install, configuration and bring-up.
"""
