"""schemathesis hooks for tests/server/test_fuzz.py (loaded with SCHEMATHESIS_HOOKS).

Authentication is a bearer token fetched from POST /api/auth/token with the fuzz account
(KNEETUNE_FUZZ_BASE, _USER, _PASSWORD in the environment) and fetched again every second,
so a case that revokes the token (a password change of that account through
PATCH /api/users/{id}) does not turn the rest of the run into 401s.
"""

from __future__ import annotations

import os
from typing import Any

import requests
import schemathesis


@schemathesis.auth(refresh_interval=1)
class FuzzToken:
    def get(self, case: Any, ctx: Any) -> str:
        r = requests.post(
            os.environ["KNEETUNE_FUZZ_BASE"] + "/api/auth/token",
            json={
                "username": os.environ["KNEETUNE_FUZZ_USER"],
                "password": os.environ["KNEETUNE_FUZZ_PASSWORD"],
            },
            timeout=30,
        )
        r.raise_for_status()
        return str(r.json()["token"])

    def set(self, case: Any, data: str, ctx: Any) -> None:
        case.headers = {**(case.headers or {}), "Authorization": f"Bearer {data}"}
