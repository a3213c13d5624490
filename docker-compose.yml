# The service in containers, for the integration suite: the API, a second API replica and nginx
# in front of both (WS /replan sessions through one port land on either), a Dask scheduler and a
# Dask worker (all but nginx from the one image). `make container-test` (podman) and `make docker-test` (docker
# compose v2, docker-compose v1 or podman-compose) build it, wait for /health and run the suite
# against it over HTTP: scripts/containers/test.sh. The API is published on loopback only.
services:
  auvplan:
    build: .
    image: auvplan:latest
    ports:
      - "127.0.0.1:${AUVPLAN_PUBLISH_PORT:-8000}:8000"
    environment:
      AUVPLAN_WORKERS: "2"
      AUVPLAN_DATA_DIR: /home/auvplan/var
      # Published on loopback only, for the test suite: anonymous on purpose. For a service
      # others reach, drop this line and mount a keys file instead (see below).
      AUVPLAN_ALLOW_ANONYMOUS: "true"
      # AUVPLAN_API_KEYS_FILE: /run/secrets/auvplan-keys
      AUVPLAN_DASK_SCHEDULER: tcp://dask-scheduler:8786
    volumes:
      - auvplan-data:/home/auvplan/var
      # - ./keys.txt:/run/secrets/auvplan-keys:ro   # `<key-id> <sha256 of the key>` a line
    depends_on:
      - dask-scheduler
      - dask-worker
  # A second replica (its own store: a job or a model lives on the replica that made it).
  auvplan-2:
    image: auvplan:latest
    environment:
      AUVPLAN_WORKERS: "1"
      AUVPLAN_DATA_DIR: /home/auvplan/var
      AUVPLAN_ALLOW_ANONYMOUS: "true"
    volumes:
      - auvplan-data-2:/home/auvplan/var
  proxy:
    build: scripts/containers/proxy
    image: auvplan-proxy:latest
    ports:
      - "127.0.0.1:${AUVPLAN_PROXY_PORT:-8080}:8080"
    healthcheck:
      test: ["NONE"]
    depends_on:
      - auvplan
      - auvplan-2
  dask-scheduler:
    image: auvplan:latest
    command: ["dask", "scheduler", "--port", "8786", "--no-dashboard"]
    healthcheck:
      test: ["NONE"]  # the image's check is the API's
  dask-worker:
    image: auvplan:latest
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--name", "dask-worker",
              "--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
    healthcheck:
      test: ["NONE"]
    depends_on:
      - dask-scheduler
volumes:
  auvplan-data:
  auvplan-data-2:
