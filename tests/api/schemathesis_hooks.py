"""Schemathesis hooks (SCHEMATHESIS_HOOKS=tests.api.schemathesis_hooks) that keep a fuzzing
run's own credential alive: every operation is fuzzed, tokens and users included, except the
one request that would revoke the run's own token or demote, deactivate or re-password its own
account, which is sent to an id that names no row instead (a 404, still checked).

The run's token and account ids come from FORCESKILL_FUZZ_TOKEN_ID and FORCESKILL_FUZZ_USER_ID,
each a comma-separated list: a run also leaves alone the credentials of the runs after it.
"""

from __future__ import annotations

import os
from typing import Any

import schemathesis

NO_ROW = 2**31 - 1  # a valid id on both databases that no row has
SELF = {
    ("DELETE", "/api/v1/tokens/{token_id}"): ("token_id", "FORCESKILL_FUZZ_TOKEN_ID"),
    ("PATCH", "/api/v1/users/{user_id}"): ("user_id", "FORCESKILL_FUZZ_USER_ID"),
}


@schemathesis.hook
def before_call(context: Any, case: Any, kwargs: dict[str, Any]) -> None:
    """Point a request at the run's own token or account to a missing row instead."""
    guarded = SELF.get((case.method.upper(), case.path))
    if guarded is None or not case.path_parameters:
        return
    name, variable = guarded
    if str(case.path_parameters.get(name)) in os.environ.get(variable, "").split(","):
        case.path_parameters[name] = NO_ROW
