# stereo-vo with Compose (docker compose, or podman-compose):
#
#   docker compose -f deploy/compose.yaml up --build vo-server    # the service
#   VO_SEQUENCES=/path/to/kitti/sequences VO_OUTPUT=./poses \
#     docker compose -f deploy/compose.yaml run --rm batch         # a batch
#
# `batch` streams every sequence folder under $VO_SEQUENCES (KITTI layout:
# one folder per sequence with times.txt, calib.txt, image_0/, image_1/) to
# vo-server and writes $VO_OUTPUT/<folder name>.txt plus the summary table;
# it waits until the server's HEALTHCHECK passes. The output folder must be
# writable by uid 10001 (the image's user): `mkdir -p poses && chmod 777 poses`.
# The default input is the repository's 30-frame KITTI excerpt.
name: stereo-vo

services:
  vo-server:
    image: localhost/stereo-vo:latest
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      args:
        SKIP_TESTS: "1"
    command:
      - /usr/local/bin/vo_server
      - --listen=0.0.0.0:50051
      - --metrics_listen=0.0.0.0:9464
      - --engine_threads=1
      - --shutdown_grace_s=20
    # Loopback only; publish on another address deliberately.
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9464:9464"
    # vo_server drains on SIGTERM: NOT_SERVING, frames in flight answered,
    # exit 0 within --shutdown_grace_s.
    stop_signal: SIGTERM
    stop_grace_period: 30s
    read_only: true
    tmpfs:
      - /tmp
    restart: unless-stopped
    # The image's HEALTHCHECK (vo_client health) is used as it is.

  batch:
    image: localhost/stereo-vo:latest
    profiles: ["batch"]
    depends_on:
      vo-server:
        condition: service_healthy
    command:
      - /usr/local/bin/vo_client
      - batch
      - --servers=vo-server:50051
      - --root=/data/sequences
      - --output_dir=/data/output
    volumes:
      - "${VO_SEQUENCES:-../tests/data}:/data/sequences:ro"
      - "${VO_OUTPUT:-./out}:/data/output"
    read_only: true
    restart: "no"
