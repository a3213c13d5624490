# PostgreSQL for docker-compose.yml's replicas (their shared store): Debian's package on the
# same base image as the service and the proxy, its cluster made at the first start on the
# data volume (/var/lib/postgresql/data), password logins (scram-sha-256) from the compose
# network, checked healthy by pg_isready.
FROM python:3.11-slim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends postgresql \
    && rm -rf /var/lib/apt/lists/* \
    && install -d -o postgres -g postgres -m 700 /var/lib/postgresql/data
COPY --chmod=755 start.sh /usr/local/bin/auvplan-postgres
ENV PGDATA=/var/lib/postgresql/data \
    AUVPLAN_DB_USER=auvplan \
    AUVPLAN_DB_NAME=auvplan
# the package's own user (its uid is assigned when the package is installed)
# hadolint ignore=DL3066
USER postgres
EXPOSE 5432
HEALTHCHECK --interval=5s --timeout=4s --start-period=30s --retries=5 \
    CMD ["bash", "-c", "/usr/lib/postgresql/*/bin/pg_isready -q -h 127.0.0.1 -U \"$AUVPLAN_DB_USER\" -d \"$AUVPLAN_DB_NAME\""]
CMD ["/usr/local/bin/auvplan-postgres"]
