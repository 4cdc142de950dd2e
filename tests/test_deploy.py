"""docker-compose.yml and the Dockerfile, checked without a Docker engine."""

import re
from pathlib import Path

import yaml

from backend.cli import add_backend_commands
from trainer.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def project_env_vars() -> set[str]:
    found = set()
    for path in [*ROOT.glob("backend/**/*.py"), *ROOT.glob("trainer/**/*.py")]:
        found |= set(re.findall(r"AVNAV_[A-Z_]+", path.read_text()))
    return found


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def test_services_volumes_and_health_check():
    c = compose()
    assert {"api", "worker", "postgres"} <= set(c["services"])
    pg = c["services"]["postgres"]
    assert "pg_isready" in " ".join(pg["healthcheck"]["test"])
    assert any(v.split(":")[0] in c["volumes"] for v in pg["volumes"])  # a named volume
    api, worker = c["services"]["api"], c["services"]["worker"]
    assert api["volumes"] == worker["volumes"]  # runs and recordings shared
    assert worker["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert "ports" not in worker  # so that --scale worker=N works
    assert api["environment"]["AVNAV_DATABASE_URL"].startswith("postgresql+psycopg://")


def test_every_command_exists_and_every_variable_is_read():
    parser = build_parser(add_backend_commands)
    known = project_env_vars()
    for name, service in compose()["services"].items():
        for var in service.get("environment", {}):
            if var.startswith("AVNAV_"):
                assert var in known, (name, var)
        command = service.get("command")
        if command and command[0] == "avnav":
            args = parser.parse_args(command[1:])  # exits (SystemExit) on an unknown command
            assert callable(args.func), (name, command)


def test_the_dockerfile_installs_like_the_readme():
    docker = (ROOT / "Dockerfile").read_text()
    make = (ROOT / "Makefile").read_text()
    assert "torch==2.13.0" in docker and "torch==2.13.0" in make
    torch_at = docker.index("torch==2.13.0")
    project_at = docker.index("pip install --no-cache-dir -e .")
    assert torch_at < project_at  # torch first, then the project, as `make setup`
    assert "npm run build" in docker  # the dashboard is built into the image
    cmd = re.search(r"^CMD \[(.*)\]$", docker, re.M).group(1)
    args = [a.strip().strip('"') for a in cmd.split(",")]
    assert build_parser(add_backend_commands).parse_args(args[1:]).func
