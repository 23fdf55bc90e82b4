#!/bin/sh
# runtime-packages.sh BINARY...: prints, one per line and sorted, the Debian
# packages that own the shared libraries the binaries link directly
# (DT_NEEDED, resolved with ldd). The runtime image installs exactly these;
# apt adds their own dependencies. Fails when a library is missing or owned by
# no package, so a runtime image can never lack a library silently.
# Used by deploy/Dockerfile's build stage.
set -eu

owner() {
  # dpkg records a library under /usr/lib or /lib (usrmerge), as the
  # soname symlink or the real file: try each spelling.
  for p in "$1" "$2" "/usr$1" "/usr$2" "${1#/usr}" "${2#/usr}"; do
    if out="$(dpkg-query -S "$p" 2>/dev/null)"; then
      echo "${out%%:*}"
      return 0
    fi
  done
  return 1
}

packages=""
for binary in "$@"; do
  [ -f "$binary" ] || { echo "runtime-packages: no file $binary" >&2; exit 1; }
  for soname in $(readelf -d "$binary" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'); do
    # ld-linux has no "=>" entry; libc6 owns it and is in every base image.
    case "$soname" in ld-linux*) continue ;; esac
    path="$(ldd "$binary" | awk -v s="$soname" '$1 == s && $2 == "=>" { print $3 }')"
    case "$path" in
      /*) ;;
      *) echo "runtime-packages: $binary: $soname not found by ldd" >&2; exit 1 ;;
    esac
    if ! package="$(owner "$path" "$(readlink -f "$path")")"; then
      echo "runtime-packages: $binary: no package owns $path" >&2
      exit 1
    fi
    packages="$packages $package"
  done
done
printf '%s\n' $packages | sort -u
