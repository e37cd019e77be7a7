# One image for every skillshot service (`docker compose up` builds it once; each service is
# the same image with a different command: `skillshot <service> ...`).
#
# Build arguments:
#   BASE_IMAGE   any Debian-based image with Python 3.11 and python3-venv (default: the official
#                slim image; tests/containers/run.sh uses a debootstrap-made local base).
#   TORCH_SPEC   the torch requirement (default torch==2.13.0, the version constraints.txt pins).
#   TORCH_INDEX  extra index for torch (default: the CPU wheels; a CUDA host passes e.g.
#                https://download.pytorch.org/whl/cu128; empty: PyPI and ./wheels only).
# Optional build-context folders (both ignored when absent):
#   wheels/      wheels preferred over any index (e.g. a local torch build: no multi-GB download).
#   certs/       *.crt CA certificates pip trusts during the build (a TLS-intercepting proxy).
#                They stay in the build stage; the final image does not contain them.
ARG BASE_IMAGE=python:3.11-slim-bookworm

# --- deps: the virtual environment with every dependency (cached until pyproject/constraints change)
FROM ${BASE_IMAGE} AS deps
LABEL org.opencontainers.image.title="skillshot"
ARG TORCH_SPEC="torch==2.13.0"
ARG TORCH_INDEX="https://download.pytorch.org/whl/cpu"
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PIP_DEFAULT_TIMEOUT=120
WORKDIR /opt/build
# `COPY <file> <optional>*`: a wildcard that matches nothing is fine once another source matches.
COPY constraints.txt wheels* /opt/build/wheels/
COPY constraints.txt certs* /opt/build/certs/
COPY pyproject.toml constraints.txt ./
RUN set -eu; \
    if ls certs/*.crt >/dev/null 2>&1; then \
        cat /etc/ssl/certs/ca-certificates.crt certs/*.crt > ca.pem 2>/dev/null || cat certs/*.crt > ca.pem; \
        export PIP_CERT=/opt/build/ca.pem; \
    fi; \
    python3 -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))' \
        > requirements.txt; \
    python3 -m venv /opt/venv; \
    index=""; if [ -n "${TORCH_INDEX}" ]; then index="--extra-index-url ${TORCH_INDEX}"; fi; \
    /opt/venv/bin/pip install --find-links wheels ${index} -c constraints.txt "${TORCH_SPEC}"; \
    /opt/venv/bin/pip install --find-links wheels -c constraints.txt -r requirements.txt "setuptools>=68" wheel

# --- the image: runtime libraries, the environment, the project (only this layer changes with the code)
FROM ${BASE_IMAGE}
LABEL org.opencontainers.image.title="skillshot" \
      org.opencontainers.image.description="skillshot services: skillshot <service> --help"
ENV PYTHONUNBUFFERED=1 \
    MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH
# EGL + Mesa (llvmpipe) for MuJoCo's offscreen renderer; a GPU host's driver takes over via libglvnd.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgles2 libgl1 \
    && rm -rf /var/lib/apt/lists/*
COPY --from=deps /opt/venv /opt/venv
WORKDIR /opt/skillshot
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY sim ./sim
COPY services ./services
RUN pip install --no-cache-dir --no-deps --no-index --no-build-isolation . \
    && rm -rf build *.egg-info \
    && mkdir -p /data/datasets /data/checkpoints

ENTRYPOINT ["skillshot"]
CMD ["--help"]
