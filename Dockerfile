# One image for every mechalab service; compose.yaml picks the command.
# BASE: any Debian-like image with Python >= 3.11 (make compose-check builds one with debootstrap
# when no registry answers: --build-arg BASE=mechalab-base:bookworm).
ARG BASE=python:3.11-slim
FROM ${BASE}

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    LAB_RECORDINGS=/data/recordings \
    PATH=/opt/venv/bin:$PATH

# PIP_CERT: a CA bundle for pip (make compose-check passes the host's, whose egress proxy it trusts)
ARG PIP_CERT=
WORKDIR /app
# the versions CI tested (docker/constraints.txt, written by `make constraints` from .venv)
COPY docker/constraints.txt ./docker/constraints.txt
COPY pyproject.toml README.md ./
COPY mechalab ./mechalab
COPY scenarios ./scenarios
RUN python3 -m venv /opt/venv \
 && pip install --quiet ${PIP_CERT:+--cert "$PIP_CERT"} -c docker/constraints.txt . \
 && mkdir -p /data/recordings
# done once here, not at every container start: the camera's calibration (~15 s of a core) and
# the robots' and pkm's compiled kernels (numba's cache next to the installed modules, and their
# ahead-of-time extensions where the image has a C compiler: without one, the services run numba's JIT)
RUN python -c "from mechalab.services.localizer.calibration import load_or_calibrate; load_or_calibrate()" \
 && python -m mechalab.services.console.kernels || python -m mechalab.services.robot_agent.warm

EXPOSE 7447
CMD ["python", "-m", "mechalab.protocol.router"]
