#!/usr/bin/env bash
# The cluster in $PGDATA made once (a superuser $AUVPLAN_DB_USER with the password
# $AUVPLAN_DB_PASSWORD, a database $AUVPLAN_DB_NAME), then the server in the foreground.
set -euo pipefail
bin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)
: "${AUVPLAN_DB_PASSWORD:?set AUVPLAN_DB_PASSWORD}"
if [ ! -s "$PGDATA/PG_VERSION" ]; then
  pw=$(mktemp)
  printf '%s\n' "$AUVPLAN_DB_PASSWORD" > "$pw"
  "$bin/initdb" -D "$PGDATA" -U "$AUVPLAN_DB_USER" --pwfile="$pw" -E UTF8 \
    --auth-local=trust --auth-host=scram-sha-256 >/dev/null
  rm -f "$pw"
  echo "host all all 0.0.0.0/0 scram-sha-256" >> "$PGDATA/pg_hba.conf"
  echo "CREATE DATABASE \"$AUVPLAN_DB_NAME\";" \
    | "$bin/postgres" --single -D "$PGDATA" -j postgres >/dev/null
  echo "postgres: cluster made in $PGDATA"
fi
exec "$bin/postgres" -D "$PGDATA" -c listen_addresses='*' -c unix_socket_directories=/tmp \
  -c max_connections=100
