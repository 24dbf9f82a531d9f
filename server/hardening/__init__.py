"""HTTP hardening of the API: security headers, the JSON body guard, request limits,
the login throttle and token revocation (docs/dev/architecture.md "Rooms")."""
