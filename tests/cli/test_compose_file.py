"""docker/compose.yaml and docker/Dockerfile agree with the code they run.

The test machines have no Docker engine (nor access to a registry), so the containers
themselves are not started here (README.md, "Docker", tells how they were run once with
docker/offline's base images): these checks catch what would break them first, a command
or option the CLI does not have, a setting the service does not read, a package the image
does not copy, an override that misses a service.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from service.settings import Settings
from topomerge.cli.main import app

DOCKER = Path(__file__).resolve().parents[2] / "docker"


def _compose() -> dict[str, Any]:
    loaded = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    assert isinstance(loaded, dict)
    return loaded


def _settings_names() -> set[str]:
    return {f"TOPOMERGE_{name.upper()}" for name in Settings.model_fields}


def test_compose_runs_two_api_replicas_without_a_worker_and_two_workers_on_postgresql() -> None:
    services = _compose()["services"]
    commands = {name: tuple(spec.get("command", ())) for name, spec in services.items()}
    apis = [n for n, c in commands.items() if c == ("topomerge", "serve", "--no-worker")]
    workers = [n for n, c in commands.items() if c[:2] == ("topomerge", "worker")]
    assert len(apis) == 2, commands
    assert len(workers) == 2, commands
    assert services["db"]["image"].startswith("postgres:")
    ports = {p for n in apis for p in services[n]["ports"]}
    assert len(ports) == 2  # each replica on its own host port
    for name in apis + workers:
        url = services[name]["environment"]["TOPOMERGE_DATABASE_URL"]
        assert url.startswith("postgresql+psycopg://")
        assert "@db:5432/" in url


@pytest.mark.parametrize("command", [("serve", "--no-worker"), ("worker",)])
def test_the_commands_compose_runs_exist_with_their_options(command: tuple[str, ...]) -> None:
    result = CliRunner().invoke(app, [*command, "--help"], terminal_width=120)
    assert result.exit_code == 0, result.output


def test_every_setting_compose_and_the_dockerfile_give_is_one_the_service_reads() -> None:
    given: set[str] = set()
    for spec in _compose()["services"].values():
        given |= {k for k in spec.get("environment", {}) if k.startswith("TOPOMERGE_")}
    dockerfile = (DOCKER / "Dockerfile").read_text()
    given |= set(re.findall(r"\b(TOPOMERGE_[A-Z_]+)=", dockerfile))
    assert given, "no TOPOMERGE_ settings found"
    unknown = sorted(given - _settings_names())
    assert not unknown, f"settings the service does not read: {unknown}"


def test_the_image_copies_every_package_the_project_installs() -> None:
    project = tomllib.loads((DOCKER.parent / "pyproject.toml").read_text())
    include = project["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = {name.split(".")[0].rstrip("*") for name in include}
    copied = set(re.findall(r"^COPY (\w+) \1$", (DOCKER / "Dockerfile").read_text(), re.M))
    assert packages <= copied, f"the Dockerfile does not copy {sorted(packages - copied)}"


def test_the_offline_override_gives_every_built_service_the_base_image_and_the_db_its_own() -> None:
    services = _compose()["services"]
    override = yaml.safe_load((DOCKER / "offline" / "compose.override.yaml").read_text())
    built = {name for name, spec in services.items() if "build" in spec}
    assert built == {"api1", "api2", "worker1", "worker2"}
    given = {
        name
        for name, spec in override["services"].items()
        if spec.get("build", {}).get("args", {}).get("PYTHON_IMAGE")
    }
    assert given == built  # a service left out would pull python:3.11-slim
    assert override["services"]["db"]["image"].startswith("topomerge-offline/postgres:")
    dockerfile = (DOCKER / "Dockerfile").read_text()
    assert re.search(r"^ARG PYTHON_IMAGE=python:3\.11-slim$", dockerfile, re.M)
    stages = re.findall(r"^FROM (\S+)", dockerfile, re.M)
    assert stages == ["${PYTHON_IMAGE}", "${PYTHON_IMAGE}"], stages
    script = (DOCKER / "offline" / "build-base-images.sh").read_text()
    for image in {
        spec["build"]["args"]["PYTHON_IMAGE"]
        for spec in override["services"].values()
        if "build" in spec
    } | {override["services"]["db"]["image"]}:
        assert image in script, f"build-base-images.sh does not make {image}"
