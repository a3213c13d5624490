#!/usr/bin/env bash
# The integration suite against the service in containers (docker-compose.yml: two API replicas
# behind the proxy on one PostgreSQL store, a Dask scheduler and a Dask worker). Builds the
# images, starts them, waits for /health, runs the suite over HTTP against the API container
# and through the proxy, and tears everything down (containers, network, volumes), also when a
# step fails. Prints the time of each step and the image size. AUVPLAN_IMAGE_TAG (default
# latest) tags the images, AUVPLAN_COMPOSE_PROJECT names the project: two runs side by side.
#
#   scripts/containers/test.sh podman   podman + podman-compose, installed with apt-get where
#                                       missing (root); the base image built locally where no
#                                       registry serves it (base-image.sh)
#   scripts/containers/test.sh auto     the first that works of docker compose v2,
#                                       docker-compose v1 and podman-compose
set -uo pipefail
cd "$(dirname "$0")/../.."
MODE=${1:-auto}
PROJECT=${AUVPLAN_COMPOSE_PROJECT:-auvplan-ct}
PYTHON=${PYTHON_BIN:-.venv/bin/python}
TESTS=${AUVPLAN_CONTAINER_TESTS:-tests/service/test_container.py tests/service/test_container_shared.py tests/service/test_http.py tests/service/test_plot.py tests/service/test_jobs.py tests/service/test_openapi_client.py}
export AUVPLAN_IMAGE_TAG=${AUVPLAN_IMAGE_TAG:-latest}
IMAGE=auvplan:$AUVPLAN_IMAGE_TAG

die() { echo "container-test: $*" >&2; exit 1; }
declare -a STEPS=()
step_start=0
begin() { step_start=$(date +%s%N); echo "== $1"; }
took() {
  local d=$((($(date +%s%N) - step_start) / 100000000))
  STEPS+=("$(printf '%-9s %5d.%d s' "$1" $((d / 10)) $((d % 10)))")
}

install_podman() {
  local pkgs="podman runc fuse-overlayfs slirp4netns uidmap containernetworking-plugins catatonit podman-compose debootstrap"
  local missing=""
  for p in $pkgs; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  [ -z "$missing" ] && return 0
  [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null || die "need:$missing (apt-get as root)"
  echo "installing:$missing"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null; } \
    || die "could not install:$missing"
}

case "$MODE" in
  podman)
    install_podman
    ENGINE=podman
    COMPOSE=(podman-compose)
    ;;
  auto)
    if docker info >/dev/null 2>&1 && docker compose version >/dev/null 2>&1; then
      ENGINE=docker; COMPOSE=(docker compose)
    elif docker info >/dev/null 2>&1 && command -v docker-compose >/dev/null; then
      ENGINE=docker; COMPOSE=(docker-compose)
    elif command -v podman-compose >/dev/null; then
      ENGINE=podman; COMPOSE=(podman-compose)
    else
      die "no container engine: need docker with compose v2 or docker-compose, or podman-compose (make container-test installs podman)"
    fi
    ;;
  *) die "usage: $0 podman|auto" ;;
esac
if [ "$ENGINE" = podman ] && [ -z "${CONTAINERS_CONF:-}" ] && [ "$(id -u)" = 0 ]; then
  export CONTAINERS_CONF=$PWD/scripts/containers/containers.conf
fi
PORT=${AUVPLAN_PUBLISH_PORT:-$("$PYTHON" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')}
export AUVPLAN_PUBLISH_PORT=$PORT
PROXY_PORT=${AUVPLAN_PROXY_PORT:-$("$PYTHON" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')}
export AUVPLAN_PROXY_PORT=$PROXY_PORT
echo "engine: $ENGINE, compose: ${COMPOSE[*]}, project $PROJECT, API on 127.0.0.1:$PORT, proxy on 127.0.0.1:$PROXY_PORT"

teardown() {
  local status=$?
  begin teardown
  if [ "$status" != 0 ]; then
    echo "-- the API container's last log lines:"
    "$ENGINE" logs --tail 40 "$(api_container)" 2>&1 | tail -40 || true
  fi
  "${COMPOSE[@]}" -p "$PROJECT" down -v >/dev/null 2>&1 || true
  # Whatever compose left (an interrupted up, a container restarted by hand):
  "$ENGINE" ps -aq --filter "label=com.docker.compose.project=$PROJECT" | xargs -r "$ENGINE" rm -f >/dev/null 2>&1
  "$ENGINE" volume ls -q --filter "label=com.docker.compose.project=$PROJECT" | xargs -r "$ENGINE" volume rm -f >/dev/null 2>&1
  "$ENGINE" network rm -f "${PROJECT}_default" >/dev/null 2>&1
  left=$("$ENGINE" ps -aq --filter "label=com.docker.compose.project=$PROJECT" | wc -l)
  took teardown
  echo "== step times"; printf '%s\n' "${STEPS[@]}"
  [ -n "${SIZE:-}" ] && echo "image $IMAGE: $SIZE"
  [ "$left" = 0 ] || { echo "container-test: $left containers left behind" >&2; status=1; }
  echo "container-test: $([ "$status" = 0 ] && echo passed || echo FAILED)"
  exit "$status"
}
api_container() {
  "$ENGINE" ps -aq --filter "label=com.docker.compose.project=$PROJECT" \
    --filter "label=com.docker.compose.service=auvplan" | head -1
}
trap teardown EXIT
trap 'exit 130' INT TERM

if [ "$ENGINE" = podman ]; then
  begin base
  ENGINE=podman bash scripts/containers/base-image.sh || die "no base image"
  took base
fi

begin build
BUILD=("$ENGINE" build -t "$IMAGE" .)
if [ "$ENGINE" = podman ]; then
  # docker format keeps the HEALTHCHECK; the build trusts this machine's CA bundle (the
  # package index may be reached only through it).
  BUILD=(podman build --format docker --network host -t "$IMAGE" .)
  [ -r /etc/ssl/certs/ca-certificates.crt ] \
    && BUILD+=(-v /etc/ssl/certs/ca-certificates.crt:/etc/ssl/certs/ca-certificates.crt:ro)
fi
"${BUILD[@]}" >"/tmp/auvplan-build-$PROJECT.log" 2>&1 \
  || { tail -30 "/tmp/auvplan-build-$PROJECT.log"; die "build failed"; }
# the proxy (nginx) in front of the two API replicas and their PostgreSQL, both Debian's
# packages on the same base image
for part in proxy postgres; do
  PART_BUILD=("$ENGINE" build -t "auvplan-$part:$AUVPLAN_IMAGE_TAG")
  if [ "$ENGINE" = podman ]; then
    PART_BUILD=(podman build --format docker --network host -t "auvplan-$part:$AUVPLAN_IMAGE_TAG")
    [ -r /etc/ssl/certs/ca-certificates.crt ] \
      && PART_BUILD+=(-v /etc/ssl/certs/ca-certificates.crt:/etc/ssl/certs/ca-certificates.crt:ro)
  fi
  PART_BUILD+=("scripts/containers/$part")
  "${PART_BUILD[@]}" >"/tmp/auvplan-$part-build.log" 2>&1 \
    || { tail -30 "/tmp/auvplan-$part-build.log"; die "$part build failed"; }
done
SIZE=$("$ENGINE" image inspect "$IMAGE" --format '{{.Size}}' | awk '{printf "%.0f MB", $1/1e6}')
took build

begin up
"${COMPOSE[@]}" -p "$PROJECT" up -d >"/tmp/auvplan-up-$PROJECT.log" 2>&1 \
  || { tail -30 "/tmp/auvplan-up-$PROJECT.log"; die "compose up failed"; }
# compose v1 and podman-compose have no --wait: poll /health
deadline=$((SECONDS + 240))
until "$PYTHON" -c "import json,sys,urllib.request; sys.exit(json.load(urllib.request.urlopen('http://127.0.0.1:$PORT/health', timeout=3))['status'] != 'ok')" 2>/dev/null; do
  [ $SECONDS -lt $deadline ] || die "the API did not become healthy in 240 s"
  sleep 1
done
until "$PYTHON" -c "import json,sys,urllib.request; sys.exit(json.load(urllib.request.urlopen('http://127.0.0.1:$PROXY_PORT/health', timeout=3))['status'] != 'ok')" 2>/dev/null; do
  [ $SECONDS -lt $deadline ] || die "the proxy did not answer /health in 240 s"
  sleep 1
done
took up

begin tests
# shellcheck disable=SC2086
AUVPLAN_BASE_URL=http://127.0.0.1:$PORT AUVPLAN_CONTAINER_ENGINE=$ENGINE \
  AUVPLAN_PROXY_URL=http://127.0.0.1:$PROXY_PORT \
  AUVPLAN_COMPOSE_PROJECT=$PROJECT "$PYTHON" -m pytest -p no:cacheprovider -q $TESTS
status=$?
took tests
[ "$status" = 0 ] || exit $status

# The keyed pass: both replicas again with the test keys and a small rate (the database, the
# Dask cluster and the proxy stay), and a key's rate counted over both through the proxy.
begin keyed
export AUVPLAN_KEYS_FILE=/run/auvplan-test-keys/keys.txt AUVPLAN_RATE_LIMIT=0.05 AUVPLAN_RATE_BURST=6
for service in auvplan auvplan-2; do
  "$ENGINE" ps -aq --filter "label=com.docker.compose.project=$PROJECT" \
    --filter "label=com.docker.compose.service=$service" | xargs -r "$ENGINE" rm -f >/dev/null
done
# compose v2 recreates what changed; podman-compose starts what is missing (the rest exists)
"${COMPOSE[@]}" -p "$PROJECT" up -d >"/tmp/auvplan-up-keyed-$PROJECT.log" 2>&1 || true
deadline=$((SECONDS + 240))
for port in "$PORT" "$PROXY_PORT"; do
  until "$PYTHON" -c "import json,sys,urllib.request; sys.exit(json.load(urllib.request.urlopen('http://127.0.0.1:$port/health', timeout=3))['status'] != 'ok')" 2>/dev/null; do
    [ $SECONDS -lt $deadline ] || { tail -30 "/tmp/auvplan-up-keyed-$PROJECT.log"; die "the keyed replicas did not become healthy in 240 s"; }
    sleep 1
  done
done
AUVPLAN_BASE_URL=http://127.0.0.1:$PORT AUVPLAN_PROXY_URL=http://127.0.0.1:$PROXY_PORT \
  AUVPLAN_KEYED_PASS=1 "$PYTHON" -m pytest -p no:cacheprovider -q tests/service/test_container_rates.py
status=$?
took keyed
exit $status
