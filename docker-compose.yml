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
    volumes:
      - auvplan-data:/home/auvplan/var
volumes:
  auvplan-data:
