"""Who may do what on the bus: logins, the access control list, the per-process logins.

With ``[bus] credentials`` (a ``user:password`` file) a session must log in to connect.
The launcher (``up``, ``run``, the UI) then gives every process it starts a login of its
own (:func:`process_logins`: user ``process.<name>``, a random password), written with
the file's users into a dictionary only the machine's user can read, and every process
applies :func:`acl` to what comes in to it (so the first process a message reaches stops
it):

- a key under ``snapcnc/@v1/<machine>/<process>/`` is written — put, delete, declared as
  a queryable or a liveliness token, replied on — by that process only (and the
  launcher, the hub that may relay for the others);
- every other user (the UI, ``snapcnc ctl``, scripts) writes nothing under
  ``snapcnc/@v1/``: it reads, subscribes and queries;
- with ``[bus] operators``, only they (and the processes) send the operator commands
  (``keys.OPERATOR_COMMANDS``).

Processes started by hand (several hosts) log in as ``[bus] user`` and are not kept off
each other's keys (docs/security.md).
"""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import Any

from protocol import keys

PROCESS_USER = "process."  # + the process name: the logins the launcher makes
LOGIN_ENV = "SNAPCNC_BUS_LOGIN"  # a child's login: {"user", "password", "credentials"}
WRITES = ["put", "delete", "declare_queryable", "liveliness_token", "reply"]
NOBODY = ["-"]  # (a subject needs a user name: one no login has)


def process_user(process: str) -> str:
    return PROCESS_USER + process


def users(path: str) -> list[str]:
    """The user names of a zenoh credentials file (``user:password`` lines)."""
    with open(path, encoding="utf-8") as f:
        return [line.split(":", 1)[0].strip() for line in f if ":" in line]


def process_logins(credentials: str, processes: list[str], directory: Path) -> tuple[
        str, dict[str, dict[str, str]]]:
    """A dictionary file in ``directory`` (mode 0600): the users of ``credentials`` and a
    new login for each of ``processes``.  Returns its path and each process's login."""
    with open(credentials, encoding="utf-8") as f:
        lines = [line.rstrip("\n") for line in f
                 if ":" in line and not line.startswith(PROCESS_USER)]
    logins = {p: {"user": process_user(p), "password": secrets.token_urlsafe(24)}
              for p in processes}
    path = directory / "bus-credentials.txt"
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write("\n".join(lines + [f"{v['user']}:{v['password']}" for v in logins.values()])
                + "\n")
    for login in logins.values():
        login["credentials"] = str(path)
    return str(path), logins


def login_env(login: dict[str, str]) -> dict[str, str]:
    """The environment that gives a child process its login."""
    return {LOGIN_ENV: json.dumps(login)}


def login_from_env() -> dict[str, str]:
    """This process's login from the launcher, if it was given one."""
    text = os.environ.get(LOGIN_ENV)
    return json.loads(text) if text else {}


def acl(names: list[str], operators: list[str]) -> dict[str, Any] | None:
    """Zenoh access control for the users ``names`` (see the module text); None where
    there is nothing to restrict."""
    procs = {n[len(PROCESS_USER):]: n for n in names if n.startswith(PROCESS_USER)}
    clients = [n for n in names if n not in procs.values()]
    rules, subjects, policies = [], [], []

    def deny(rule_id: str, messages: list[str], key_exprs: list[str], who: list[str]):
        rules.append({"id": rule_id, "permission": "deny", "flows": ["ingress"],
                      "messages": messages, "key_exprs": key_exprs})
        subjects.append({"id": rule_id, "usernames": who or NOBODY})
        policies.append({"rules": [rule_id], "subjects": [rule_id]})

    if operators:
        deny("operator-commands", ["query"], keys.operator_commands(),
             [n for n in clients if n not in operators])
    if procs:
        deny("clients-write", WRITES, [f"{keys.ROOT}/**"], clients)
        relay = procs.get(keys.LAUNCHER)
        for process, user in procs.items():
            if process != keys.LAUNCHER:
                deny(f"{process}-keys", WRITES, [f"{keys.ROOT}/*/{process}/**"],
                     [u for u in procs.values() if u not in (user, relay)])
    if not rules:
        return None
    return {"enabled": True, "default_permission": "allow", "rules": rules,
            "subjects": subjects, "policies": policies}
