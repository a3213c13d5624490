# auvplan service image: slim Python, locked dependencies, non-root, health-checked.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    AUVPLAN_HOST=0.0.0.0 \
    AUVPLAN_PORT=8000 \
    AUVPLAN_DATA_DIR=/home/auvplan/var \
    MPLCONFIGDIR=/tmp/matplotlib

WORKDIR /app
COPY constraints.txt pyproject.toml README.md ./
COPY service ./service
COPY solvers ./solvers
COPY schemas ./schemas
COPY examples ./examples
RUN pip install --no-cache-dir -c constraints.txt . \
    && useradd --create-home --uid 10001 auvplan \
    && mkdir -p /home/auvplan/var \
    && chown 10001 /home/auvplan/var

# Bound to 0.0.0.0, the service refuses to start without API keys: mount a keys file
# (`<key-id> <sha256 of the key>` lines) and name it, e.g.
#   docker run -v "$PWD/keys.txt:/run/secrets/auvplan-keys:ro" \
#     -e AUVPLAN_API_KEYS_FILE=/run/secrets/auvplan-keys -p 8000:8000 auvplan
# or say AUVPLAN_ALLOW_ANONYMOUS=true to serve anyone who can reach the port.
USER 10001
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4).status == 200 else 1)"]
CMD ["uvicorn", "service.main:app", "--host", "0.0.0.0", "--port", "8000"]
