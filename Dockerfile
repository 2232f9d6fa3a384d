# One image for every mechalab service; compose.yaml picks the command.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    LAB_RECORDINGS=/data/recordings

WORKDIR /app
COPY pyproject.toml README.md ./
COPY protocol ./protocol
COPY services ./services
COPY scenarios ./scenarios
RUN pip install . && mkdir -p /data/recordings

EXPOSE 7447
CMD ["python", "-m", "protocol.router"]
