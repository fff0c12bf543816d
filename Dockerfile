# syntax=docker/dockerfile:1
# exorehab dashboard server: see docs/deploy.md ("Deploy at a clinic").
#
# Two stages on the same slim Python base:
#   build:   a virtual environment in /opt/venv with the project installed in it, by
#            the README's install steps (tests/deploy/test_docker.py checks that the
#            `python3 -m venv` and `pip install` lines below match the README's);
#   runtime: the same base, with /opt/venv and the browser UI's files (static/, plain
#            HTML/CSS/JS, no build step) copied in and nothing else (no compilers, no
#            source tree), run as an unprivileged user.
# The venv lives at the same path in both stages: its scripts name their interpreter
# by absolute path. The install is not editable here (the README's `-e` points back at
# a source tree that the runtime stage does not have).
ARG PYTHON_IMAGE=python:3.11-slim

FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY app ./app
COPY control ./control
COPY plant ./plant
RUN python3 -m venv /opt/venv && /opt/venv/bin/pip install --no-cache-dir .

FROM ${PYTHON_IMAGE} AS runtime
LABEL org.opencontainers.image.title="exorehab" \
      org.opencontainers.image.description="Robot-assisted upper-limb rehabilitation: sessions server and therapist dashboard" \
      org.opencontainers.image.licenses="Apache-2.0"
RUN groupadd --system --gid 10001 exorehab \
    && useradd --system --no-log-init --uid 10001 --gid exorehab \
       --home-dir /home/exorehab --create-home --shell /usr/sbin/nologin exorehab \
    && mkdir -p /data \
    && chown exorehab:exorehab /data \
    && chmod 0700 /data
COPY --from=build /opt/venv /opt/venv
# The therapist's UI, served at / (app/server/ui.py finds it by EXOREHAB_STATIC_DIR).
COPY static /opt/exorehab/static
# Configuration is by environment (EXOREHAB_*, see app/server/settings.py). Production
# is the default here: the server refuses to start without a real token key, given
# as EXOREHAB_SECRET_KEY or, better, a secret file named by EXOREHAB_SECRET_KEY_FILE.
ENV PATH="/opt/venv/bin:${PATH}" \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    EXOREHAB_ENV=production \
    EXOREHAB_DATA_DIR=/data \
    EXOREHAB_STATIC_DIR=/opt/exorehab/static \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    MPLCONFIGDIR=/tmp/matplotlib
USER 10001:10001
WORKDIR /home/exorehab
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
CMD ["exorehab", "serve", "--host", "0.0.0.0", "--port", "8000"]
