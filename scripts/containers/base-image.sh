#!/usr/bin/env bash
# A local stand-in for python:3.11-slim where no container registry can be reached: Debian
# bookworm (debootstrap --variant=minbase) with Python 3.11 and a venv first on PATH (as the
# real image has `python` and `pip` first on PATH), imported and tagged with the real image's
# name so that the Dockerfile's FROM resolves locally. Nothing is done when an image of that
# name is already there; AUVPLAN_PULL_BASE=1 tries to pull the real one first.
#
# Usage: ENGINE=podman scripts/containers/base-image.sh   (needs root and debootstrap)
set -euo pipefail
ENGINE=${ENGINE:-podman}
NAME=docker.io/library/python:3.11-slim

if "$ENGINE" image inspect "$NAME" >/dev/null 2>&1; then
  echo "base image: $NAME is present"
  exit 0
fi
if [ "${AUVPLAN_PULL_BASE:-0}" = 1 ] && timeout 120 "$ENGINE" pull "$NAME"; then
  exit 0
fi
command -v debootstrap >/dev/null || { echo "base image: debootstrap is needed" >&2; exit 1; }
root=$(mktemp -d /var/tmp/auvplan-base.XXXXXX)
trap 'rm -rf "$root"' EXIT
echo "base image: building a stand-in for $NAME from Debian bookworm (debootstrap)"
# The mirror is the one this machine's apt uses (debootstrap's default where none is found).
mirror=$(grep -hoE '^(URIs:|deb) +https?://[^ ]+/debian/?( |$)' \
  /etc/apt/sources.list.d/*.sources /etc/apt/sources.list 2>/dev/null \
  | head -1 | awk '{print $2}' || true)
debootstrap --variant=minbase --include=python3.11,python3-venv,ca-certificates \
  bookworm "$root" ${mirror:+"$mirror"} >"$root.log" 2>&1 \
  || { tail -20 "$root.log" >&2; rm -f "$root.log"; exit 1; }
rm -f "$root.log"
chroot "$root" python3.11 -m venv /opt/python
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* \
  "$root"/usr/share/doc "$root"/usr/share/man "$root"/usr/share/locale
tar -C "$root" -c . | "$ENGINE" import \
  --change 'ENV PATH=/opt/python/bin:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
  --change 'ENV LANG=C.UTF-8' \
  --change 'CMD ["python3"]' \
  - "$NAME" >/dev/null
echo "base image: $NAME is a local stand-in ($("$ENGINE" image inspect "$NAME" --format '{{.Size}}') bytes)"
