# The mechalab fleet as containers (`docker compose up`).  `lab up` runs the very same services as
# local processes: it reads this file, interpolates ${VAR:-default} with its own values (loopback
# endpoints, a free router port, the run id) and runs each `command` with `python` = its own
# interpreter.  tests/console/test_compose.py keeps the two in step.
#
# Access control is on here by default: the router applies mechalab/protocol/secure/router.json5
# (user/password for every session; only the console may command robots and rigs, only the
# localizer may publish poses), so every service is a client of the router and has its identity.
# `lab up` runs without it unless `--secure` (LAB_SECURE=0: no router rules, identities unused).
#
# The rigs (heli, pkm) are the profile `rigs`: `docker compose up` runs the robot fleet alone,
# `docker compose --profile rigs up` the whole lab; `lab up` honours the same profiles (`--profile`).
# The project's name comes from .env (COMPOSE_PROJECT_NAME=mechalab), which Compose v1 reads too
# (it refuses a top-level `name:`).

x-lab-env: &lab-env
  LAB_FLEET: ${LAB_FLEET:-lab}
  LAB_ZENOH_MODE: ${LAB_ZENOH_MODE:-client}
  LAB_ZENOH_CONNECT: ${LAB_ZENOH_CONNECT:-tcp/router:7447}
  LAB_ZENOH_LISTEN: ${LAB_ZENOH_LISTEN:-tcp/0.0.0.0:0}
  LAB_ZENOH_CONFIG: ${LAB_ZENOH_CONFIG:-}
  LAB_SECURE: ${LAB_SECURE:-1}
  LAB_TIME_SCALE: ${LAB_TIME_SCALE:-1}
  LAB_EPOCH: ${LAB_EPOCH:-0}
  LAB_RUN_ID: ${LAB_RUN_ID:-compose}
  LAB_RERUN: ${LAB_RERUN:-save}
  LAB_RERUN_VIA: ${LAB_RERUN_VIA:-bus}  # the services log over the bus; the `rerun` service writes the .rrd files
  LAB_RECORDINGS: ${LAB_RECORDINGS:-/data/recordings}
  LAB_SCENARIO: ${LAB_SCENARIO:-}
  LAB_FAULTS: ${LAB_FAULTS:-}
  LAB_CAMERA: ${LAB_CAMERA:-rendered}
  LAB_LINK: ${LAB_LINK:-rs232}
  LAB_LOG: ${LAB_LOG:-INFO}
  LAB_KERNELS: ${LAB_KERNELS:-aot}  # the compiled kernels from their ahead-of-time extension, not numba's JIT

x-lab-service: &lab-service
  image: mechalab:latest
  build: .
  init: true
  stop_grace_period: 5s
  volumes:
    - ./recordings:/data/recordings
    - ./scenarios:/app/scenarios:ro

services:
  router:
    <<: *lab-service
    command: ["python", "-m", "mechalab.protocol.router"]
    environment:
      <<: *lab-env
      LAB_ROUTER_LISTEN: ${LAB_ROUTER_LISTEN:-tcp/0.0.0.0:7447}
      LAB_RT_PRIORITY: ${LAB_RT_PRIORITY:-10}  # SCHED_RR once live: the lab's time goes first (priority.py)
    cap_add: [SYS_NICE]  # for SCHED_RR; without it the service runs at its niceness and says so
    ports:
      - "7447:7447"

  # The one process that imports rerun-sdk (~65 MB of RSS): it writes every service's recording
  # (recordings/<run>/<service>.rrd, or the viewer), replaying what each logged over the bus.
  # Started before the services that log to it and stopped after them (depends_on).
  rerun:
    <<: *lab-service
    command: ["python", "-m", "mechalab.services.console.rerun_writer"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: recorder
      LAB_ZENOH_PASSWORD: ${LAB_PW_RECORDER:-recorder-lab-secret}
      LAB_RERUN_VIA: direct
      LAB_NICE: ${LAB_NICE_RECORDER:-5}  # behind the camera and the robots, as the recorder
    depends_on: [router]

  localizer:
    <<: *lab-service
    command: ["python", "-m", "mechalab.services.localizer"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: localizer
      LAB_ZENOH_PASSWORD: ${LAB_PW_LOCALIZER:-localizer-lab-secret}
      LAB_RT_PRIORITY: ${LAB_RT_PRIORITY:-10}  # SCHED_RR once live: the lab's time goes first (priority.py)
    cap_add: [SYS_NICE]  # for SCHED_RR; without it the service runs at its niceness and says so
    depends_on: [router, rerun]

  robots:
    <<: *lab-service
    command: ["python", "-m", "mechalab.services.robot_agent", "--robots", "${LAB_ROBOTS:-1-4}"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: robot
      LAB_ZENOH_PASSWORD: ${LAB_PW_ROBOT:-robot-lab-secret}
      LAB_RT_PRIORITY: ${LAB_RT_PRIORITY:-10}  # SCHED_RR once live: the lab's time goes first (priority.py)
    cap_add: [SYS_NICE]  # for SCHED_RR; without it the service runs at its niceness and says so
    depends_on: [router, rerun]

  # A manipulator swarm (a `kind: manipulator` scenario): one agent process per member, LAB_ROBOT
  # its id.  `lab up --scenario S` runs this service once per member in place of `robots`; with
  # Docker, one container per member:
  #   for r in 1 2 3 4; do LAB_SCENARIO=/app/scenarios/S LAB_ROBOT=$r \
  #     docker compose --profile swarm run -d --name manipulator-$r manipulator; done
  # Bigger fleets the same way: `lab up` runs `robots` once per LAB_ROBOTS_PER_PROCESS (32) robots
  # (`--robots 33-64` ...); with Docker, one `robots` container per such range.
  manipulator:
    <<: *lab-service
    profiles: [swarm]
    command: ["python", "-m", "mechalab.services.manipulator", "--scenario", "${LAB_SCENARIO:-}",
              "--robot", "${LAB_ROBOT:-1}"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: robot
      LAB_ZENOH_PASSWORD: ${LAB_PW_ROBOT:-robot-lab-secret}
      LAB_RT_PRIORITY: ${LAB_RT_PRIORITY:-10}  # SCHED_RR once live: the lab's time goes first (priority.py)
    cap_add: [SYS_NICE]  # for SCHED_RR; without it the service runs at its niceness and says so
    depends_on: [router, rerun]

  recorder:
    <<: *lab-service
    command: ["python", "-m", "mechalab.services.console.recorder"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: recorder
      LAB_ZENOH_PASSWORD: ${LAB_PW_RECORDER:-recorder-lab-secret}
      LAB_DB: ${LAB_DB:-}
      LAB_NICE: ${LAB_NICE_RECORDER:-5}  # behind the camera and the robots (it batches: nothing lost)
    depends_on: [router]

  heli:
    <<: *lab-service
    profiles: [rigs]
    command: ["python", "-m", "mechalab.services.heli"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: rig
      LAB_ZENOH_PASSWORD: ${LAB_PW_RIG:-rig-lab-secret}
      LAB_NICE: ${LAB_NICE_RIGS:-10}  # the rigs yield to the camera and the robots on a full machine
    depends_on: [router, rerun]

  pkm:
    <<: *lab-service
    profiles: [rigs]
    command: ["python", "-m", "mechalab.services.pkm"]
    environment:
      <<: *lab-env
      LAB_ZENOH_USER: rig
      LAB_ZENOH_PASSWORD: ${LAB_PW_RIG:-rig-lab-secret}
      LAB_NICE: ${LAB_NICE_RIGS:-10}
    depends_on: [router, rerun]

  # Sweeps on a Dask cluster, the profile `sweep`: a scheduler and workers from this image
  # (`docker compose --profile sweep up`, then `lab sweep ... --scheduler tcp://127.0.0.1:8786`;
  # the workers: LAB_SWEEP_WORKERS processes of one thread each). Not lab services: `lab up` does
  # not run them (x-lab-launch), and `lab sweep` without --scheduler starts a local cluster of its
  # own. A user's law a sweep runs must be importable on the workers (installed in the image).
  scheduler:
    <<: *lab-service
    profiles: [sweep]
    x-lab-launch: false
    command: ["python", "-m", "distributed.cli.dask_scheduler", "--host", "${LAB_SWEEP_HOST:-0.0.0.0}",
              "--port", "${LAB_SWEEP_PORT:-8786}", "--no-dashboard"]
    ports:
      - "127.0.0.1:8786:8786"  # this machine only

  sweep-worker:
    <<: *lab-service
    profiles: [sweep]
    x-lab-launch: false
    command: ["python", "-m", "distributed.cli.dask_worker", "tcp://${LAB_SWEEP_SCHEDULER:-scheduler}:${LAB_SWEEP_PORT:-8786}",
              "--nworkers", "${LAB_SWEEP_WORKERS:-2}", "--nthreads", "1", "--no-dashboard"]
    depends_on: [scheduler]
