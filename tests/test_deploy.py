"""docker-compose.yml and the Dockerfile, checked without a Docker engine."""

import re
import shlex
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


def commands(command: list[str]) -> list[list[str]]:
    """The programs a service's command runs: itself, or each step of ``sh -c "a && exec b"``."""
    if command[:2] != ["sh", "-c"]:
        return [command] if command else []
    steps = [shlex.split(step) for step in command[2].split("&&")]
    return [step[1:] if step[0] == "exec" else step for step in steps]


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


def test_the_ray_profile_is_a_head_nodes_and_a_driver_on_the_same_storage():
    services = compose()["services"]
    ray = {name: s for name, s in services.items() if "ray" in s.get("profiles", [])}
    assert set(ray) == {"ray-head", "ray-node", "ray-driver"}
    assert not any("profiles" in services[n] for n in ("api", "worker", "postgres"))
    assert "--head" in ray["ray-head"]["command"]
    assert "ray-head:6379" in ray["ray-node"]["command"]
    # The driver joins the cluster as a node without CPUs (a Ray driver must run on a node),
    # then becomes the worker; it stops before the nodes (it depends on them).
    joins, drives = commands(ray["ray-driver"]["command"])
    assert joins[:2] == ["ray", "start"] and joins[joins.index("--num-cpus") + 1] == "0"
    assert drives[:4] == ["avnav", "worker", "--executor", "ray"] and "ray-head:6379" in drives
    assert ray["ray-driver"]["depends_on"]["ray-node"]["condition"] == "service_started"
    probe = ray["ray-head"]["healthcheck"]["test"]
    compile(probe[-1], "healthcheck", "exec")  # the python -c probe is valid Python
    for name in ("ray-node", "ray-driver"):
        ups = ray[name]["depends_on"]
        assert ups["ray-head"]["condition"] == ups["postgres"]["condition"] == "service_healthy"
    for s in ray.values():
        # The run's process may land on any node: same database, same runs folder, same token.
        assert s["volumes"] == services["api"]["volumes"]
        assert s["environment"]["AVNAV_DATABASE_URL"].startswith("postgresql+psycopg://")
        assert s["environment"]["RAY_AUTH_TOKEN"].startswith("${RAY_AUTH_TOKEN:?")


def test_every_command_exists_and_every_variable_is_read():
    from ray.scripts.scripts import cli as ray_cli

    parser = build_parser(add_backend_commands)
    known = project_env_vars()
    for name, service in compose()["services"].items():
        for var in service.get("environment", {}):
            if var.startswith("AVNAV_"):
                assert var in known, (name, var)
        for argv in commands(service.get("command") or []):
            if argv[0] == "avnav":
                args = parser.parse_args(argv[1:])  # exits (SystemExit) on an unknown command
                assert callable(args.func), (name, argv)
            elif argv[0] == "ray":
                # Ray's own CLI parses the options (an unknown one raises) without starting Ray.
                ray_cli.commands[argv[1]].make_context(argv[1], argv[2:])
            else:
                raise AssertionError(f"{name}: {argv[0]} is not a command this image has")
    assert "ray>=" in (ROOT / "pyproject.toml").read_text()  # the extra the Dockerfile installs


def test_the_dockerfile_installs_like_the_readme():
    docker = (ROOT / "Dockerfile").read_text()
    make = (ROOT / "Makefile").read_text()
    assert "torch==2.13.0" in docker and "torch==2.13.0" in make
    torch_at = docker.index("torch==2.13.0")
    project_at = docker.index("pip install --no-cache-dir -e '.[ray]'")
    assert torch_at < project_at  # torch first, then the project, as `make setup`
    assert "npm run build" in docker  # the dashboard is built into the image
    cmd = re.search(r"^CMD \[(.*)\]$", docker, re.M).group(1)
    args = [a.strip().strip('"') for a in cmd.split(",")]
    assert build_parser(add_backend_commands).parse_args(args[1:]).func
