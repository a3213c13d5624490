# The service in a container, for the integration suite: `make docker-test` (needs a Docker
# engine) builds it, waits for its HEALTHCHECK and runs tests/service against it over HTTP.
services:
  auvplan:
    build: .
    image: auvplan:latest
    ports:
      - "127.0.0.1:8000:8000"
    environment:
      AUVPLAN_WORKERS: "2"
      AUVPLAN_DATA_DIR: /home/auvplan/var
      # Published on loopback only, for the test suite: anonymous on purpose. For a service
      # others reach, drop this line and mount a keys file instead (see below).
      AUVPLAN_ALLOW_ANONYMOUS: "true"
      # AUVPLAN_API_KEYS_FILE: /run/secrets/auvplan-keys
    volumes:
      - auvplan-data:/home/auvplan/var
      # - ./keys.txt:/run/secrets/auvplan-keys:ro   # `<key-id> <sha256 of the key>` a line
volumes:
  auvplan-data:
