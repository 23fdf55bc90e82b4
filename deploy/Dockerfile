# stereo-vo: vo_server (gRPC stereo visual odometry) and vo_client in one
# runtime image. Built by podman, buildah or docker from the repository root:
#
#   podman build --network host --format docker -f deploy/Dockerfile \
#     --ignorefile deploy/Dockerfile.dockerignore -t localhost/stereo-vo:dev .
#
# (docker BuildKit picks up deploy/Dockerfile.dockerignore by itself.)
# --format docker keeps the HEALTHCHECK: the OCI image format has no field
# for it, and podman drops it with a warning otherwise.
#
# Build arguments:
#   BASE_IMAGE  any Debian 12 image; the default is the one
#               scripts/container-test.sh makes with debootstrap, since no
#               registry is reachable here.
#   SKIP_TESTS  1: build only vo_server and vo_client, no unit tests (CI has
#               already run them on the host).
#   JOBS        parallel compile jobs (the build machines have 2 cores).
#
# The runtime stage installs no packages: it copies the exact library files
# the binaries were linked with from the build stage (deploy/runtime-libs.sh).

ARG BASE_IMAGE=localhost/debian:bookworm-minbase

# --- Debian 12 with updates and security fixes -------------------------------
FROM ${BASE_IMAGE} AS debian
# debootstrap's base only lists "bookworm main"; the official image lists the
# same suites in deb822 form. Replace both with one explicit list, all on
# deb.debian.org (the only host the build can reach).
RUN rm -f /etc/apt/sources.list.d/debian.sources \
 && printf '%s\n' \
      'deb http://deb.debian.org/debian bookworm main' \
      'deb http://deb.debian.org/debian bookworm-updates main' \
      'deb http://deb.debian.org/debian-security bookworm-security main' \
      > /etc/apt/sources.list \
 && printf '%s\n' 'APT::Install-Recommends "false";' 'APT::Install-Suggests "false";' \
      > /etc/apt/apt.conf.d/90stereo-vo-no-recommends
ENV DEBIAN_FRONTEND=noninteractive LANG=C.UTF-8
# Security and point-release updates of the base packages, once, for both the
# build and the runtime stage: the runtime image reuses the base's own
# libraries (libc, libstdc++, zlib, ...), so they must be the versions the
# build stage links with. The package list is what runtime-libs.sh checks
# that against.
RUN apt-get update \
 && apt-get -y upgrade \
 && apt-get clean \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin \
 && mkdir -p /usr/share/stereo-vo \
 && dpkg-query -W -f='${Package} ${Version}\n' > /usr/share/stereo-vo/base-packages.txt

# --- build-deps: the toolchain and -dev packages -----------------------------
FROM debian AS build-deps
# The project's own package list (scripts/setup.sh), so the image builds with
# what CI builds with. Its own stage: cached until setup.sh changes, and
# scripts/container-test.sh keeps it tagged between runs.
COPY scripts/setup.sh /src/scripts/setup.sh
RUN /src/scripts/setup.sh && rm -rf /var/lib/apt/lists/*

# --- build: compile, run the unit tests, collect the runtime libraries -------
FROM build-deps AS build

COPY . /src
ARG SKIP_TESTS=0
ARG JOBS=2
# SKIP_TESTS=1 builds only the two binaries; otherwise everything, then the
# unit tests (labels core, server, client). The end-to-end tests (label e2e)
# start servers and belong to CI on the host, not to an image build.
RUN set -eu; \
    if [ "${SKIP_TESTS}" = "1" ]; then \
      cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DVO_BUILD_TESTS=OFF -DVO_BUILD_BENCH=OFF; \
      cmake --build /build -j"${JOBS}" --target vo_server vo_client; \
    else \
      cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DVO_BUILD_BENCH=OFF; \
      cmake --build /build -j"${JOBS}"; \
      ctest --test-dir /build --output-on-failure -j"${JOBS}" -LE e2e; \
    fi
# The runtime libraries are derived, not hand-kept: the DT_NEEDED closure
# of the two binaries as resolved here, minus what the base image has, with
# GDAL replaced by a stub (see runtime-libs.sh).
COPY deploy/runtime-libs.sh /usr/local/bin/runtime-libs.sh
RUN set -eu; \
    mkdir -p /out/rootfs/usr/local/bin; \
    for b in vo_server vo_client; do \
      cp "/build/bin/$b" /out/rootfs/usr/local/bin/; \
      strip --strip-unneeded "/out/rootfs/usr/local/bin/$b"; \
    done; \
    bash /usr/local/bin/runtime-libs.sh /out/rootfs \
      /out/rootfs/usr/local/bin/vo_server /out/rootfs/usr/local/bin/vo_client

# --- runtime: the base image, the two binaries and their libraries ----------
# No apt-get here: the package dependencies of libopencv-*406 would bring
# Mesa and LLVM (~190 MB, via libglx0) and GDAL with its dependencies
# (~140 MB, via libopencv-imgcodecs406), none of which the binaries load.
# /usr/share/stereo-vo/runtime-libraries.txt lists every library with the
# Debian package and version it was copied from (for scanners and licences;
# the packages' copyright files are under /usr/share/doc).
FROM debian AS runtime
RUN useradd --system --uid 10001 --user-group --home-dir /nonexistent --no-create-home \
      --shell /usr/sbin/nologin vo \
 && mkdir -p /data && chown vo:vo /data
COPY --from=build /out/rootfs/ /
RUN ldconfig \
 && if ldd /usr/local/bin/vo_server /usr/local/bin/vo_client | grep 'not found'; then \
      echo "a linked library is missing from the runtime image" >&2; exit 1; \
    fi \
 && /usr/local/bin/vo_server --version && /usr/local/bin/vo_client --version

LABEL org.opencontainers.image.title="stereo-vo" \
      org.opencontainers.image.description="gRPC stereo visual odometry service (vo_server) and client (vo_client)" \
      org.opencontainers.image.licenses="proprietary"

USER 10001:10001
WORKDIR /data
EXPOSE 50051
# vo_server handles SIGTERM itself (it runs as PID 1 here): health goes
# NOT_SERVING, new sessions are refused, frames in flight are answered, exit 0.
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=5s --start-period=5s --retries=3 \
  CMD ["/usr/local/bin/vo_client", "health", "--server=127.0.0.1:50051", "--rpc_timeout_s=3"]
CMD ["/usr/local/bin/vo_server", "--listen=0.0.0.0:50051"]
