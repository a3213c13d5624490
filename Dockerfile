# auvplan service image: slim Python, locked dependencies, non-root, health-checked, with the
# indirect method's shooting functions compiled to C ahead (the served image has no compiler).

# The service and its dependencies: the served image is this stage plus the compiled libraries.
FROM python:3.11-slim AS app

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    OMP_NUM_THREADS=1 \
    OPENBLAS_NUM_THREADS=1 \
    MKL_NUM_THREADS=1 \
    AUVPLAN_HOST=0.0.0.0 \
    AUVPLAN_PORT=8000 \
    AUVPLAN_DATA_DIR=/home/auvplan/var \
    AUVPLAN_CACHE_DIR=/home/auvplan/.cache/auvplan \
    MPLCONFIGDIR=/tmp/matplotlib

WORKDIR /app
COPY constraints.txt pyproject.toml README.md ./
COPY service ./service
COPY solvers ./solvers
COPY schemas ./schemas
COPY examples ./examples
RUN pip install --no-cache-dir -c constraints.txt . \
    && useradd --create-home --uid 10001 auvplan \
    && mkdir -p /home/auvplan/var /home/auvplan/.cache/auvplan \
    && chown -R 10001 /home/auvplan/var /home/auvplan/.cache

# The common shooting structures (0, 1 and 2 obstacles on the default grid, in still water and
# in a uniform current) compiled with gcc (30-70 s each); the build fails unless all six
# compile and need no library beyond libc and libm (ldd: none at all; their few undefined
# symbols, sin, cos, log, fmin, fmax, are libm's, found in the process that loads them).
# gcc and libc6-dev are Debian's, unpinned: libc6-dev must match the base image's libc6.
FROM app AS codegen
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
RUN AUVPLAN_CACHE_DIR=/opt/auvplan-cache python -m solvers.indirect.codegen --warm --currents \
    | tee /tmp/warm.log \
    && [ "$(grep -c ': compiled in' /tmp/warm.log)" = 6 ] \
    && ldd /opt/auvplan-cache/codegen/*.so | tee /tmp/ldd.log \
    && ! grep -vE '^/|statically linked|linux-vdso|/libc\.so|/libm\.so|ld-linux' /tmp/ldd.log

FROM app
COPY --from=codegen --chown=10001 /opt/auvplan-cache/codegen /home/auvplan/.cache/auvplan/codegen
# The libraries above load without a compiler (checked against their digest, their description
# and the VM's values); a structure not among them, or a library rejected, stays on CasADi's VM.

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
