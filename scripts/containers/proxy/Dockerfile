# nginx in front of two API replicas (docker-compose.yml's proxy): Debian's package on the same
# base image as the service, WebSocket upgrades passed through, a session kept on the replica
# its connection opened on (nginx forwards a connection, not its messages); the replicas'
# names re-resolved every few seconds (a restarted replica may come back at another address).
FROM python:3.11-slim
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends nginx \
    && rm -rf /var/lib/apt/lists/* \
    && nginx -v
COPY nginx.conf /etc/nginx/nginx.conf.in
EXPOSE 8080
# the container's DNS server written into the configuration (nginx re-resolves the replicas'
# names through it), then nginx once both names resolve
CMD ["sh", "-c", "r=$(awk '/^nameserver/ {print $2; exit}' /etc/resolv.conf); sed \"s/@RESOLVER@/$r/\" /etc/nginx/nginx.conf.in > /etc/nginx/nginx.conf && until getent hosts auvplan >/dev/null && getent hosts auvplan-2 >/dev/null; do sleep 1; done; exec nginx -g 'daemon off;'"]
