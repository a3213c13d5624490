# The service in containers, for the integration suite and as a deployment: two API replicas
# behind nginx (any request lands on either; a WS /replan session stays on the replica it
# opened on), both on one PostgreSQL store (jobs, ICS models, key rates and the sessions' last
# plans shared: any replica answers for any of them), a Dask scheduler and a Dask worker that
# run the jobs (all but nginx and PostgreSQL from the one image). `make container-test`
# (podman) and `make docker-test` (docker compose v2, docker-compose v1 or podman-compose)
# build it, wait for /health and run the suite against it over HTTP:
# scripts/containers/test.sh. The API and the proxy are published on loopback only.
# AUVPLAN_IMAGE_TAG names the images' tag (default latest).
x-replica: &replica
  image: auvplan:${AUVPLAN_IMAGE_TAG:-latest}
  environment: &replica-env
    AUVPLAN_WORKERS: "1"
    AUVPLAN_DATA_DIR: /home/auvplan/var
    # Published on loopback only, for the test suite: anonymous on purpose. For a service
    # others reach, drop this line, mount a keys file (see below) and set AUVPLAN_KEYS_FILE
    # to it (/run/secrets/auvplan-keys).
    AUVPLAN_ALLOW_ANONYMOUS: "true"
    AUVPLAN_DASK_SCHEDULER: tcp://dask-scheduler:8786
    # The shared store. Another database: its postgresql:// URL here (and no db service).
    AUVPLAN_DATABASE_URL: postgresql://auvplan:${AUVPLAN_DB_PASSWORD:-auvplan-test-only}@db:5432/auvplan
    AUVPLAN_DATABASE_WAIT: "120"  # PostgreSQL starts beside it
    # A replica that dies leaves its job to another after this many seconds.
    AUVPLAN_JOB_LEASE: "10"
    # Keys and rates: none in the suite's first pass (anonymous); its keyed pass names the
    # test keys' file (mounted below) and a rate, to count a key's rate over both replicas.
    AUVPLAN_API_KEYS_FILE: ${AUVPLAN_KEYS_FILE}  # unset: none (anonymous)
    AUVPLAN_RATE_LIMIT: ${AUVPLAN_RATE_LIMIT:-10}
    AUVPLAN_RATE_BURST: ${AUVPLAN_RATE_BURST:-20}
  depends_on:
    - db
    - dask-scheduler
    - dask-worker
services:
  auvplan:
    <<: *replica
    build: .
    ports:
      - "127.0.0.1:${AUVPLAN_PUBLISH_PORT:-8000}:8000"
    environment:
      <<: *replica-env
      AUVPLAN_WORKERS: "2"
    volumes:
      - auvplan-data:/home/auvplan/var
      - ./scripts/containers/test-keys:/run/auvplan-test-keys:ro  # the keyed pass's only
      # - ./keys.txt:/run/secrets/auvplan-keys:ro   # `<key-id> <sha256 of the key>` a line
  # The second replica: the same store, so the same jobs, models and rates.
  auvplan-2:
    <<: *replica
    volumes:
      - auvplan-data-2:/home/auvplan/var
      - ./scripts/containers/test-keys:/run/auvplan-test-keys:ro
  db:
    build: scripts/containers/postgres
    image: auvplan-postgres:${AUVPLAN_IMAGE_TAG:-latest}
    environment:
      AUVPLAN_DB_PASSWORD: ${AUVPLAN_DB_PASSWORD:-auvplan-test-only}
    volumes:
      - auvplan-db:/var/lib/postgresql/data
  proxy:
    build: scripts/containers/proxy
    image: auvplan-proxy:${AUVPLAN_IMAGE_TAG:-latest}
    ports:
      - "127.0.0.1:${AUVPLAN_PROXY_PORT:-8080}:8080"
    healthcheck:
      test: ["NONE"]
    depends_on:
      - auvplan
      - auvplan-2
  dask-scheduler:
    image: auvplan:${AUVPLAN_IMAGE_TAG:-latest}
    command: ["dask", "scheduler", "--port", "8786", "--no-dashboard"]
    healthcheck:
      test: ["NONE"]  # the image's check is the API's
  dask-worker:
    image: auvplan:${AUVPLAN_IMAGE_TAG:-latest}
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--name", "dask-worker",
              "--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
    healthcheck:
      test: ["NONE"]
    depends_on:
      - dask-scheduler
volumes:
  auvplan-data:
  auvplan-data-2:
  auvplan-db:
