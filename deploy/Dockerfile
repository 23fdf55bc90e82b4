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
# Both stages install from the same apt sources in the same build, so the
# runtime libraries are exactly the versions the binaries were linked with.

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

# --- build-deps: the toolchain and -dev packages -----------------------------
FROM debian AS build-deps
# The project's own package list (scripts/setup.sh), so the image builds with
# what CI builds with. Its own stage: cached until setup.sh changes, and
# scripts/container-test.sh keeps it tagged between runs.
COPY scripts/setup.sh /src/scripts/setup.sh
RUN /src/scripts/setup.sh && rm -rf /var/lib/apt/lists/*

# --- build: compile, run the unit tests, pick the runtime packages -----------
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
# The runtime package set is derived, not hand-kept: the packages that own
# the libraries the two binaries link directly (see runtime-packages.sh).
COPY deploy/runtime-packages.sh /usr/local/bin/runtime-packages.sh
RUN set -eu; \
    mkdir -p /out/bin; \
    for b in vo_server vo_client; do \
      cp "/build/bin/$b" /out/bin/; \
      strip --strip-unneeded "/out/bin/$b"; \
    done; \
    sh /usr/local/bin/runtime-packages.sh /out/bin/vo_server /out/bin/vo_client \
      > /out/runtime-packages.txt; \
    echo "runtime packages: $(tr '\n' ' ' < /out/runtime-packages.txt)"

# --- runtime: the two binaries and their shared libraries --------------------
FROM debian AS runtime
# Files dpkg leaves out of the runtime image. The packages stay installed
# (apt and scanners see them); only files neither binary can ever load go:
# - libLLVM-15, libz3 and the Mesa DRI drivers (~190 MB): libopencv-core406
#   depends on libglx0, which depends on Mesa, whose drivers pull in LLVM.
#   vo_server links libGLX but never creates a GL context, the only thing
#   that would load a driver.
# - PROJ and GDAL data (~25 MB): GDAL is linked by libopencv_imgcodecs
#   (see below) but only used for geo formats, never for our PNG/JPEG.
# - documentation, man pages, locales.
# The ldd check after the COPY below fails the build if this ever removes a
# library the binaries link.
RUN printf '%s\n' \
      'path-exclude=/usr/lib/*/libLLVM-*' \
      'path-exclude=/usr/lib/*/libz3.so*' \
      'path-exclude=/usr/lib/*/dri/*' \
      'path-exclude=/usr/share/proj/*' \
      'path-exclude=/usr/share/gdal/*' \
      'path-exclude=/usr/share/doc/*' \
      'path-include=/usr/share/doc/*/copyright' \
      'path-exclude=/usr/share/man/*' \
      'path-exclude=/usr/share/info/*' \
      'path-exclude=/usr/share/locale/*' \
      'path-exclude=/usr/share/lintian/*' \
      > /etc/dpkg/dpkg.cfg.d/90stereo-vo-runtime
# Only the packages the binaries need, without recommends. This cannot drop
# GDAL: libopencv_imgcodecs.so.406 itself has DT_NEEDED libgdal.so.32, so
# libopencv-imgcodecs406 hard-depends on libgdal32 (not a recommend).
COPY --from=build /out/runtime-packages.txt /usr/share/stereo-vo/runtime-packages.txt
RUN apt-get update \
 && xargs -a /usr/share/stereo-vo/runtime-packages.txt apt-get install -y --no-install-recommends \
 && apt-get clean \
 && rm -rf /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/debconf/*-old \
      /var/log/apt /var/log/dpkg.log /var/log/alternatives.log \
 && useradd --system --uid 10001 --user-group --home-dir /nonexistent --no-create-home \
      --shell /usr/sbin/nologin vo \
 && mkdir -p /data && chown vo:vo /data

COPY --from=build /out/bin/vo_server /out/bin/vo_client /usr/local/bin/
RUN if ldd /usr/local/bin/vo_server /usr/local/bin/vo_client | grep 'not found'; then \
      echo "a linked library is missing from the runtime image" >&2; exit 1; \
    fi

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
