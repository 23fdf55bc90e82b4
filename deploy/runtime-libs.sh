#!/bin/bash
# runtime-libs.sh OUT BINARY...: assembles, under OUT, the shared libraries
# the binaries load (their full DT_NEEDED closure as ldd resolves it here, in
# the build stage), for deploy/Dockerfile's runtime stage to COPY on top of
# the same Debian base. Nothing is installed with apt in the runtime image,
# so it holds what the binaries can load and nothing else: no Mesa/LLVM
# (pulled by libopencv-core406's package dependencies), no data packages.
#
#   OUT/usr/lib/x86_64-linux-gnu/SONAME   each library (a file, not a link)
#   OUT/usr/share/doc/PACKAGE/copyright   licence of every package copied from
#   OUT/usr/share/stereo-vo/runtime-libraries.txt   soname, package, version
#
# Libraries owned by a package of the base image (BASE_PACKAGES, written by
# the Dockerfile's `debian` stage) are left out: the runtime image has them
# already, at the same version (checked: fails otherwise).
#
# STUB_LIBS (space-separated sonames; default libgdal.so.32) are replaced by
# a stub that defines only the functions the closure imports from them, each
# returning 0. libopencv_imgcodecs links GDAL (~136 MB with its own
# dependencies: poppler, HDF5, NetCDF, ICU, x265, PROJ, ...) but calls it only
# for cv::IMREAD_LOAD_GDAL, which stereo-vo never passes (it decodes PNG and
# JPEG with IMREAD_GRAYSCALE). Were it called anyway, GDALOpen returns NULL
# and OpenCV reports "cannot decode", it does not crash. The stub fails the
# build if any imported symbol is not a function.
set -euo pipefail

OUT="$1"
shift
BASE_PACKAGES="${BASE_PACKAGES:-/usr/share/stereo-vo/base-packages.txt}"
STUB_LIBS="${STUB_LIBS-libgdal.so.32}"
LIBDIR=/usr/lib/x86_64-linux-gnu
die() { echo "runtime-libs: $*" >&2; exit 1; }

needed() { readelf -d "$1" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'; }
is_stub() { case " ${STUB_LIBS} " in *" $1 "*) return 0 ;; esac; return 1; }

# soname -> path, as the dynamic loader resolves them for these binaries.
declare -A PATH_OF
while read -r soname arrow path _; do
  [[ "${arrow}" == "=>" ]] || continue
  [[ "${path}" == /* ]] || die "${soname} not found by ldd"
  PATH_OF["${soname}"]="${path}"
done < <(ldd "$@")

# The closure, walking DT_NEEDED; a stubbed library's own dependencies are
# not followed (the stub has none).
declare -A SEEN
queue=()
for binary in "$@"; do mapfile -t -O "${#queue[@]}" queue < <(needed "${binary}"); done
while [[ ${#queue[@]} -gt 0 ]]; do
  soname="${queue[0]}"
  queue=("${queue[@]:1}")
  [[ -z "${SEEN[${soname}]:-}" ]] || continue
  SEEN["${soname}"]=1
  case "${soname}" in ld-linux*) continue ;; esac
  [[ -n "${PATH_OF[${soname}]:-}" ]] || die "${soname}: no path from ldd"
  is_stub "${soname}" && continue
  mapfile -t -O "${#queue[@]}" queue < <(needed "${PATH_OF[${soname}]}")
done

# Package owning each file, from dpkg's file lists in one pass
# (dpkg-query -S per library takes minutes on a big dpkg database). dpkg
# records a library under /usr/lib or /lib (usrmerge), as the soname link or
# the real file: every spelling is looked up.
candidates="$(mktemp)"
for soname in "${!SEEN[@]}"; do
  [[ -n "${PATH_OF[${soname}]:-}" ]] || continue
  for p in "${PATH_OF[${soname}]}" "$(readlink -f "${PATH_OF[${soname}]}")"; do
    printf '%s\n%s\n%s\n' "${p}" "/usr${p}" "${p#/usr}"
  done
done | sort -u > "${candidates}"
declare -A OWNER_OF
while IFS= read -r line; do
  # /var/lib/dpkg/info/PACKAGE[:ARCH].list:FILE
  list="${line%%.list:*}"
  package="${list##*/}"
  OWNER_OF["${line#*.list:}"]="${package%%:*}"
done < <(grep -HFx -f "${candidates}" /var/lib/dpkg/info/*.list)
rm -f "${candidates}"
owner() {
  local p
  for p in "$1" "$2" "/usr$1" "/usr$2" "${1#/usr}" "${2#/usr}"; do
    if [[ -n "${OWNER_OF[${p}]:-}" ]]; then echo "${OWNER_OF[${p}]}"; return 0; fi
  done
  return 1
}
base_version() { awk -v p="$1" '$1 == p { print $2 }' "${BASE_PACKAGES}"; }

mkdir -p "${OUT}${LIBDIR}" "${OUT}/usr/share/stereo-vo"
manifest="${OUT}/usr/share/stereo-vo/runtime-libraries.txt"
: > "${manifest}"
copied=0 skipped=0 bytes=0
for soname in $(printf '%s\n' "${!SEEN[@]}" | sort); do
  case "${soname}" in ld-linux*) continue ;; esac
  path="${PATH_OF[${soname}]}"
  real="$(readlink -f "${path}")"
  package="$(owner "${path}" "${real}")" || die "no package owns ${path}"
  version="$(dpkg-query -W -f='${Version}' "${package}")"
  if is_stub "${soname}"; then
    # Every symbol some object of the closure imports that the real library
    # defines; all must be functions (T).
    objects=("$@")
    for other in "${!SEEN[@]}"; do
      [[ -n "${PATH_OF[${other}]:-}" ]] && ! is_stub "${other}" && objects+=("${PATH_OF[${other}]}")
    done
    nm -D --undefined-only "${objects[@]}" 2>/dev/null | awk 'NF >= 2 { print $NF }' | sed 's/@.*//' \
      | sort -u > /tmp/undefined.txt
    nm -D --defined-only "${real}" | awk '{ print $3, $2 }' | sed 's/@[^ ]*//' | sort -u > /tmp/defined.txt
    join /tmp/undefined.txt /tmp/defined.txt > /tmp/imported.txt
    [[ -s /tmp/imported.txt ]] || die "nothing imports from ${soname}: drop it from STUB_LIBS"
    if awk '$2 != "T"' /tmp/imported.txt | grep . >/dev/null; then
      die "${soname}: non-function symbols imported, cannot stub: $(awk '$2 != "T"' /tmp/imported.txt | tr '\n' ' ')"
    fi
    stub_c="/tmp/stub-${soname}.c"
    {
      echo "/* Stub of ${soname} (${package} ${version}) for the stereo-vo runtime image. */"
      n=0
      while read -r symbol _; do
        echo "long stub_${n}(void) __asm__(\"${symbol}\");"
        echo "long stub_${n}(void) { return 0; }"
        n=$((n + 1))
      done < /tmp/imported.txt
    } > "${stub_c}"
    gcc -shared -fPIC -O2 -Wl,-soname,"${soname}" -o "${OUT}${LIBDIR}/${soname}" "${stub_c}"
    echo "runtime-libs: ${soname}: stub with $(wc -l < /tmp/imported.txt) functions" >&2
    echo "${soname} ${package} ${version} stub($(wc -l < /tmp/imported.txt) functions return 0)" >> "${manifest}"
    continue
  fi
  bv="$(base_version "${package}")"
  if [[ -n "${bv}" ]]; then
    [[ "${bv}" == "${version}" ]] \
      || die "${package} is ${version} here but ${bv} in the base image (the runtime would differ)"
    skipped=$((skipped + 1))
    echo "${soname} ${package} ${version} base" >> "${manifest}"
    continue
  fi
  cp "${real}" "${OUT}${LIBDIR}/${soname}"
  strip --strip-unneeded "${OUT}${LIBDIR}/${soname}" 2>/dev/null || true
  bytes=$((bytes + $(stat -c %s "${OUT}${LIBDIR}/${soname}")))
  if [[ -f "/usr/share/doc/${package}/copyright" && ! -e "${OUT}/usr/share/doc/${package}/copyright" ]]; then
    mkdir -p "${OUT}/usr/share/doc/${package}"
    cp "/usr/share/doc/${package}/copyright" "${OUT}/usr/share/doc/${package}/"
  fi
  echo "${soname} ${package} ${version} copied" >> "${manifest}"
  copied=$((copied + 1))
done
sort -o "${manifest}" "${manifest}"
echo "runtime-libs: ${copied} libraries copied ($((bytes / 1000000)) MB), ${skipped} already in the base image" >&2
