"""compose.yaml and the Dockerfile describe the same fleet that ``lab up`` runs."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest
import yaml

from mechalab.protocol.errors import ConfigError
from mechalab.services.console.compose import COMPOSE_FILE, interpolate, load_compose, local_command
from mechalab.services.console.launcher import Fleet, LaunchOptions

REPO = Path(__file__).resolve().parents[2]
RAW = yaml.safe_load(COMPOSE_FILE.read_text())


def _module_of(cmd: tuple[str, ...]) -> str:
    assert cmd[0] == "python" and cmd[1] == "-m", f"command {cmd} must be 'python -m <module>'"
    return cmd[2]


@pytest.mark.parametrize("name", list(RAW["services"]))
def test_every_command_resolves_to_a_runnable_module_of_this_project(name: str) -> None:
    """A lab service runs a module of this project; the sweeps' Dask cluster (``x-lab-launch:
    false``) runs distributed's own, installed with it."""
    spec = load_compose()[name]
    module = _module_of(spec.command)
    if not spec.launch:
        assert module.split(".")[:2] == ["distributed", "cli"] and "sweep" in spec.profiles, spec
        assert importlib.util.find_spec(module) is not None, module
        return
    assert module.split(".")[:2] in (["mechalab", "protocol"], ["mechalab", "services"])
    found = importlib.util.find_spec(module)
    assert found is not None, f"{name}: module {module} not found"
    origin = Path(found.origin or "")
    if origin.name == "__init__.py":  # a package: must have __main__
        assert (origin.parent / "__main__.py").is_file(), f"{module} has no __main__.py"
    assert REPO in origin.resolve().parents


def test_launcher_runs_exactly_the_compose_commands_and_environment(tmp_path: Path) -> None:
    fleet = Fleet(LaunchOptions(port=17447, robots=3, recordings=tmp_path, run_id="r1", profiles=("rigs",)))
    fleet._vars = fleet.variables()
    specs = {s.name: s for s in fleet.specs()}
    raw = load_compose(COMPOSE_FILE, fleet._vars)
    assert list(specs) == [n for n in raw if raw[n].launch and n != "manipulator"]  # not the swarm's, the sweeps'
    assert next(iter(specs)) == "router"
    for name, spec in specs.items():
        cmd = local_command(spec)
        assert cmd[0] == sys.executable
        assert tuple(cmd[1:]) == raw[name].command[1:]
        assert spec.environment == raw[name].environment
    assert specs["robots"].command[-1] == "1-3"
    env = specs["localizer"].environment
    assert env["LAB_ZENOH_CONNECT"] == "tcp/127.0.0.1:17447"
    assert env["LAB_ZENOH_LISTEN"] == "tcp/127.0.0.1:0"
    assert env["LAB_RUN_ID"] == "r1"
    assert specs["router"].environment["LAB_ROUTER_LISTEN"] == "tcp/127.0.0.1:17447"


def test_lab_up_honours_composes_profiles(tmp_path: Path) -> None:
    """As ``docker compose up``: the rigs (profile ``rigs``) only when their profile is asked for
    or they are named; an unknown profile refused."""
    def names(**kw: object) -> list[str]:
        fleet = Fleet(LaunchOptions(port=17447, robots=3, recordings=tmp_path, run_id="r1", **kw))  # type: ignore[arg-type]
        fleet._vars = fleet.variables()
        return [s.name for s in fleet.specs()]

    assert {n for n, s in RAW["services"].items() if "rigs" in s.get("profiles", [])} == {"heli", "pkm"}
    assert names() == ["router", "rerun", "localizer", "robots", "recorder"]
    assert names(profiles=("rigs",)) == ["router", "rerun", "localizer", "robots", "recorder", "heli", "pkm"]
    assert names(only=("heli",)) == ["router", "rerun", "heli"]  # as compose: with what it depends on
    assert names(only=("heli",), rerun="off") == ["router", "heli"]  # nothing to write: no writer
    assert names(only=("heli",), without=("rerun",)) == ["router", "heli"]
    with pytest.raises(ConfigError,
                       match=r"unknown profile\(s\) \['gpu'\]; compose.yaml has \['rigs', 'swarm', 'sweep'\]"):
        names(profiles=("gpu",))


def test_the_launcher_runs_the_robots_in_processes_of_its_own(tmp_path: Path) -> None:
    """``lab up`` is the one supervisor: it splits a fleet over processes (LAB_ROBOTS_PER_PROCESS
    each, every one the compose service with its own LAB_ROBOTS) and runs a swarm's members as the
    kind's agent service once each; no service starts processes of its own."""
    def fleet(**kw: object) -> Fleet:
        f = Fleet(LaunchOptions(port=17447, recordings=tmp_path, run_id="r1", **kw))  # type: ignore[arg-type]
        f._vars = f.variables()
        return f

    f = fleet(robots=70, only=("robots",), extra_env={"LAB_ROBOTS_PER_PROCESS": "32"})
    specs = {s.name: s for s in f.specs()}
    assert list(specs) == ["router", "rerun", "robots-1", "robots-2", "robots-3"]
    assert [specs[f"robots-{k}"].command[-1] for k in (1, 2, 3)] == ["1-32", "33-64", "65-70"]
    assert f.robot_processes["robots-3"] == ("robot_agent", tuple(range(65, 71)))
    one = fleet(robots=4)
    assert [s.name for s in one.specs()] == ["router", "rerun", "localizer", "robots", "recorder"]
    assert one.robot_processes == {"robots": ("robot_agent", (1, 2, 3, 4))}

    swarm = fleet(scenario=REPO / "scenarios" / "manip_arrowhead_4.yaml", only=("robots",))
    specs = {s.name: s for s in swarm.specs()}
    assert list(specs) == ["router", "rerun", "manipulator-0", "manipulator-1", "manipulator-2",
                           "manipulator-3"]  # A0..A3
    cmd = specs["manipulator-2"].command
    assert cmd[2:4] == ("mechalab.services.manipulator", "--scenario") and cmd[-2:] == ("--robot", "2")
    assert swarm.robot_processes["manipulator-2"] == ("manipulator", (2,))

    with pytest.raises(ConfigError, match="LAB_ROBOTS_PER_PROCESS='0' must be an integer >= 1"):
        fleet(robots=4, extra_env={"LAB_ROBOTS_PER_PROCESS": "0"}).specs()
    with pytest.raises(ConfigError, match="manipulator runs the robots of a manipulator scenario"):
        fleet(robots=4, only=("manipulator",)).specs()
    with pytest.raises(ConfigError, match="sweep: the Dask cluster of sweeps on a cluster, not a lab service"):
        fleet(robots=4, profiles=("sweep",)).specs()


def test_compose_defaults_are_the_container_network() -> None:
    specs = load_compose(COMPOSE_FILE, {})
    assert specs["localizer"].environment["LAB_ZENOH_CONNECT"] == "tcp/router:7447"
    assert specs["router"].environment["LAB_ROUTER_LISTEN"] == "tcp/0.0.0.0:7447"
    assert "7447:7447" in RAW["services"]["router"]["ports"]
    for name, svc in RAW["services"].items():
        assert svc["image"] == "mechalab:latest", name
        assert svc["build"] == ".", name
        if name != "router" and svc.get("x-lab-launch", True):  # the lab's services, not the sweeps' cluster
            assert "router" in svc["depends_on"], name


def test_every_variable_compose_uses_is_one_the_launcher_sets() -> None:
    def strings(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        if isinstance(node, dict):
            return [s for v in node.values() for s in strings(v)]
        if isinstance(node, list):
            return [s for v in node for s in strings(v)]
        return []

    used = {v for s in strings(RAW) for v in re.findall(r"\$\{([A-Z_]+)", s)}
    assert "LAB_ZENOH_CONNECT" in used
    fleet = Fleet(LaunchOptions(port=1))
    set_by_launcher = set(fleet.variables())
    optional = {"LAB_ZENOH_CONFIG", "LAB_FAULTS", "LAB_LOG",  # passed through when the user sets them
                "LAB_NICE_RIGS", "LAB_NICE_RECORDER", "LAB_RT_PRIORITY",
                "LAB_ROBOT",  # set per swarm member (Fleet._robot_processes)
                "LAB_SWEEP_HOST", "LAB_SWEEP_PORT", "LAB_SWEEP_SCHEDULER", "LAB_SWEEP_WORKERS"}  # compose only
    assert used - optional <= set_by_launcher, used - optional - set_by_launcher


def test_dockerfile_installs_this_project_for_every_service() -> None:
    """The image: a base of Python >= 3.11 by default (``--build-arg BASE=…`` another), the
    packages copied, installed under the tested versions, the calibration done at build."""
    text = (REPO / "Dockerfile").read_text()
    m = re.search(r"^ARG BASE=python:(\d+)\.(\d+)", text, re.M)
    assert m and (int(m.group(1)), int(m.group(2))) >= (3, 11)
    assert re.search(r"^FROM \$\{BASE\}", text, re.M)
    for pkg in ("mechalab", "pyproject.toml", "docker/constraints.txt"):
        assert re.search(rf"^COPY {pkg}\b", text, re.M), pkg
    assert re.search(r"pip install --quiet .*-c docker/constraints.txt \.", text)
    assert "load_or_calibrate()" in text
    pinned = dict(line.split("==") for line in (REPO / "docker" / "constraints.txt").read_text().split())
    for dist in ("eclipse-zenoh", "numpy", "rerun-sdk", "msgpack", "pyserial"):
        assert dist in pinned, dist


def test_interpolation_semantics() -> None:
    v = {"SET": "x", "EMPTY": ""}
    assert interpolate("${SET:-d}/${EMPTY:-d}/${UNSET:-d}", v) == "x/d/d"
    assert interpolate("${SET-d}/${EMPTY-d}/${UNSET-d}", v) == "x//d"
    assert interpolate("${SET:+alt}/${UNSET:+alt}", v) == "alt/"
    assert interpolate("$SET $$SET", v) == "x $SET"
    assert interpolate("${UNSET:-${SET}}", v) == "x"
    with pytest.raises(ConfigError, match="required variable UNSET"):
        interpolate("${UNSET:?give it}", v, "here")
    with pytest.raises(ConfigError, match="unsupported interpolation"):
        interpolate("${a b}", v, "here")


def test_bad_compose_files(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("services:\n  a:\n    command: []\n")
    with pytest.raises(ConfigError, match="command"):
        load_compose(f)
    f.write_text("nothing: here\n")
    with pytest.raises(ConfigError, match="services"):
        load_compose(f)
    with pytest.raises(ConfigError, match="not found"):
        load_compose(tmp_path / "missing.yaml")


def test_compose_identities_are_the_routers_and_the_acl_names_them() -> None:
    """Every service of compose.yaml has an identity of the credentials dictionary, with its
    password as the default; the ACL's subjects name only known identities."""
    import json

    import zenoh

    from mechalab.protocol.bus import ROUTER_CONFIG, all_credentials

    creds = all_credentials()
    doc = yaml.safe_load(COMPOSE_FILE.read_text())
    for name, svc in doc["services"].items():
        if name == "router" or not svc.get("x-lab-launch", True):  # the sweeps' cluster is not on the bus
            continue
        env = svc["environment"]
        user = env["LAB_ZENOH_USER"]
        assert user in creds, (name, user)
        assert env["LAB_ZENOH_PASSWORD"] == f"${{LAB_PW_{user.upper()}:-{creds[user]}}}", name
    acl = json.loads(zenoh.Config.from_file(str(ROUTER_CONFIG)).get_json("access_control"))
    assert acl["enabled"]
    for subject in acl["subjects"]:
        assert set(subject["usernames"]) <= set(creds), subject
    assert "console" not in acl["subjects"][0]["usernames"] and "localizer" not in acl["subjects"][1]["usernames"]


def test_the_camera_and_robots_go_before_the_rigs_and_the_recorder() -> None:
    """Priorities as compose.yaml states them (LAB_NICE, applied by each service to itself), and
    what a service does with the variable: lowers its own priority once, refuses a bad value."""
    import subprocess

    nice = {n: int(s.environment.get("LAB_NICE") or 0) for n, s in load_compose().items()}
    assert nice["localizer"] == nice["robots"] == nice["router"] == 0
    assert nice["heli"] == nice["pkm"] == 10 and nice["recorder"] == 5
    code = ("from mechalab.protocol.node import apply_priority as a; import os; b = os.nice(0); "
            "print(a({'LAB_NICE': '7'}) - b, a({'LAB_NICE': '7'}) - b)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.split() == ["7", "7"]  # once per process, not cumulative
    from mechalab.protocol.node import apply_priority

    for bad in ("x", "25"):
        with pytest.raises(ConfigError, match="LAB_NICE"):
            apply_priority({"LAB_NICE": bad})
