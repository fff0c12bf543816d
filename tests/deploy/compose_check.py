"""A validator for ``compose.yaml``: a JSON Schema of the Compose keys we use, then the
cross-references that a schema cannot express.

The official compose-spec JSON schema is not available offline here (PyPI's
``docker-compose`` 1.29 bundles a copy, but pins PyYAML < 6 and jsonschema < 4, which
conflict with this project's test tools), so this is our own, narrower schema, written
against the Compose Specification: every service key must be one it knows (a typo such
as ``depend_on`` or ``healthckeck`` fails), and the values we rely on are typed. Then
``check`` verifies what makes the file work: images or builds, declared volumes and
secrets, ``depends_on`` targets that exist and have a healthcheck when waited on,
bind-mounted files that exist, and durations that Docker parses.

``check(doc, root)`` returns a list of problems (empty when the file is valid).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import jsonschema

DURATION = r"^([0-9]+(\.[0-9]+)?(ns|us|ms|s|m|h))+$"
_string_list = {"type": "array", "items": {"type": "string"}}
_env = {
    "oneOf": [
        {
            "type": "object",
            "additionalProperties": {"type": ["string", "number", "boolean", "null"]},
        },
        {"type": "array", "items": {"type": "string", "pattern": "^[^=]+(=.*)?$"}},
    ]
}
_healthcheck = {
    "type": "object",
    "additionalProperties": False,
    "properties": {
        "test": {
            "oneOf": [
                {"type": "string"},
                {
                    "type": "array",
                    "minItems": 1,
                    "items": {"type": "string"},
                    "prefixItems": [{"enum": ["CMD", "CMD-SHELL", "NONE"]}],
                },
            ]
        },
        "interval": {"type": "string", "pattern": DURATION},
        "timeout": {"type": "string", "pattern": DURATION},
        "start_period": {"type": "string", "pattern": DURATION},
        "start_interval": {"type": "string", "pattern": DURATION},
        "retries": {"type": "integer", "minimum": 0},
        "disable": {"type": "boolean"},
    },
}
_depends_on = {
    "oneOf": [
        _string_list,
        {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "additionalProperties": False,
                "required": ["condition"],
                "properties": {
                    "condition": {
                        "enum": [
                            "service_started",
                            "service_healthy",
                            "service_completed_successfully",
                        ]
                    },
                    "restart": {"type": "boolean"},
                    "required": {"type": "boolean"},
                },
            },
        },
    ]
}
_volume_mount = {
    "oneOf": [
        {"type": "string", "pattern": r"^[^:]+:/[^:]*(:(ro|rw|z|Z|ro,z|ro,Z))?$"},
        {
            "type": "object",
            "required": ["type", "target"],
            "properties": {
                "type": {"enum": ["volume", "bind", "tmpfs", "npipe", "cluster"]},
                "source": {"type": "string"},
                "target": {"type": "string"},
                "read_only": {"type": "boolean"},
            },
        },
    ]
}
_service_secrets = {
    "type": "array",
    "items": {
        "oneOf": [
            {"type": "string"},
            {
                "type": "object",
                "required": ["source"],
                "properties": {
                    "source": {"type": "string"},
                    "target": {"type": "string"},
                    "uid": {"type": "string"},
                    "gid": {"type": "string"},
                    "mode": {"type": "integer"},
                },
                "additionalProperties": False,
            },
        ]
    },
}
SERVICE = {
    "type": "object",
    "additionalProperties": False,
    "patternProperties": {"^x-": {}},
    "properties": {
        "build": {
            "oneOf": [
                {"type": "string"},
                {
                    "type": "object",
                    "properties": {
                        "context": {"type": "string"},
                        "dockerfile": {"type": "string"},
                        "target": {"type": "string"},
                        "args": _env,
                    },
                    "additionalProperties": False,
                },
            ]
        },
        "image": {"type": "string", "pattern": r"^[a-z0-9][a-z0-9._/:@-]*$"},
        "restart": {"enum": ["no", "always", "on-failure", "unless-stopped"]},
        "environment": _env,
        "env_file": {"oneOf": [{"type": "string"}, _string_list]},
        "secrets": _service_secrets,
        "volumes": {"type": "array", "items": _volume_mount},
        "expose": {"type": "array", "items": {"type": ["string", "integer"]}},
        "ports": {
            "type": "array",
            "items": {
                "type": "string",
                "pattern": r"^(\d+\.\d+\.\d+\.\d+:)?\d+(:\d+)?(/(tcp|udp))?$",
            },
        },
        "depends_on": _depends_on,
        "healthcheck": _healthcheck,
        "command": {"oneOf": [{"type": "string"}, _string_list]},
        "entrypoint": {"oneOf": [{"type": "string"}, _string_list]},
        "user": {"type": "string"},
        "working_dir": {"type": "string"},
        "read_only": {"type": "boolean"},
        "tmpfs": {"oneOf": [{"type": "string"}, _string_list]},
        "cap_drop": _string_list,
        "cap_add": _string_list,
        "ulimits": {
            "type": "object",
            "additionalProperties": {
                "oneOf": [
                    {"type": "integer"},
                    {
                        "type": "object",
                        "properties": {"soft": {"type": "integer"}, "hard": {"type": "integer"}},
                        "required": ["soft", "hard"],
                        "additionalProperties": False,
                    },
                ]
            },
        },
        "security_opt": _string_list,
        "labels": _env,
        "networks": {"oneOf": [_string_list, {"type": "object"}]},
        "logging": {"type": "object"},
        "stop_grace_period": {"type": "string", "pattern": DURATION},
        "deploy": {"type": "object"},
        "init": {"type": "boolean"},
        "container_name": {"type": "string"},
    },
}
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "additionalProperties": False,
    "patternProperties": {"^x-": {}},
    "required": ["services"],
    "properties": {
        "name": {"type": "string", "pattern": "^[a-z0-9][a-z0-9_-]*$"},
        "services": {
            "type": "object",
            "minProperties": 1,
            "additionalProperties": SERVICE,
        },
        "volumes": {
            "type": "object",
            "additionalProperties": {"type": ["object", "null"]},
        },
        "secrets": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "oneOf": [
                    {"required": ["file"]},
                    {"required": ["environment"]},
                    {"required": ["external"]},
                ],
                "properties": {
                    "file": {"type": "string"},
                    "environment": {"type": "string"},
                    "external": {"type": "boolean"},
                    "name": {"type": "string"},
                },
                "additionalProperties": False,
            },
        },
        "networks": {"type": "object"},
        "configs": {"type": "object"},
    },
}


def _mount_source(mount: Any) -> tuple[str, str] | None:
    """``(kind, source)`` of a volumes entry: kind "bind" for paths, "volume" for names."""
    if isinstance(mount, dict):
        source = mount.get("source")
        return (mount["type"], source) if source else None
    source = mount.split(":", 1)[0]
    return ("bind" if source.startswith((".", "/", "~")) else "volume", source)


def check(doc: Any, root: Path) -> list[str]:
    problems = [
        f"{'/'.join(map(str, e.absolute_path)) or '(top)'}: {e.message}"
        for e in jsonschema.Draft202012Validator(SCHEMA).iter_errors(doc)
    ]
    if problems:
        return problems
    services: dict[str, Any] = doc["services"]
    volumes = set(doc.get("volumes") or {})
    secrets = doc.get("secrets") or {}
    for name, svc in services.items():
        where = f"services/{name}"
        if "image" not in svc and "build" not in svc:
            problems.append(f"{where}: neither image nor build")
        build = svc.get("build")
        if build is not None:
            context = root / (build if isinstance(build, str) else build.get("context", "."))
            dockerfile = "Dockerfile" if isinstance(build, str) else build.get("dockerfile")
            if not (context / (dockerfile or "Dockerfile")).is_file():
                problems.append(f"{where}/build: no {dockerfile} in {context}")
        deps = svc.get("depends_on") or {}
        for dep in deps:
            if dep not in services:
                problems.append(f"{where}/depends_on: no service {dep!r}")
            elif (
                isinstance(deps, dict)
                and deps[dep]["condition"] == "service_healthy"
                and "healthcheck" not in services[dep]
            ):
                problems.append(f"{where}/depends_on: {dep!r} is waited on but has no healthcheck")
            if dep == name:
                problems.append(f"{where}/depends_on: depends on itself")
        for mount in svc.get("volumes") or []:
            got = _mount_source(mount)
            if got is None:
                continue
            kind, source = got
            if kind == "volume" and source not in volumes:
                problems.append(f"{where}/volumes: named volume {source!r} is not declared")
            if kind == "bind" and not (root / source).exists():
                problems.append(f"{where}/volumes: bind source {source!r} does not exist")
        for entry in svc.get("secrets") or []:
            source = entry if isinstance(entry, str) else entry["source"]
            if source not in secrets:
                problems.append(f"{where}/secrets: secret {source!r} is not declared")
        env = svc.get("environment") or {}
        if isinstance(env, list):
            env = dict(e.split("=", 1) if "=" in e else (e, None) for e in env)
        attached = {
            e if isinstance(e, str) else e.get("target", e["source"])
            for e in svc.get("secrets") or []
        }
        for key, value in env.items():
            m = re.fullmatch(r"/run/secrets/([^/]+)", str(value or ""))
            if m and m.group(1) not in attached:
                problems.append(f"{where}/environment/{key}: secret {m.group(1)!r} not attached")
        for port in svc.get("ports") or []:
            if int(port.split(":")[-1].split("/")[0]) > 65535:
                problems.append(f"{where}/ports: {port!r} out of range")
    for name, secret in secrets.items():
        if "file" in secret and not (root / secret["file"]).parent.is_dir():
            problems.append(f"secrets/{name}: the directory of {secret['file']!r} does not exist")
    used = {
        got[1]
        for svc in services.values()
        for mount in svc.get("volumes") or []
        if (got := _mount_source(mount)) and got[0] == "volume"
    }
    problems += [f"volumes/{v}: declared but never mounted" for v in sorted(volumes - used)]
    return problems
