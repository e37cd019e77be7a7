# One image for every skillshot service: `docker compose up` builds it once.
# BASE_IMAGE: any Debian-based image with Python >= 3.11 (default: the official slim image).
# TORCH_SPEC / TORCH_INDEX: which torch build to install (CPU wheels by default; on a GPU host
# pass TORCH_INDEX=https://download.pytorch.org/whl/cu128 or a local wheel directory).
ARG BASE_IMAGE=python:3.11-slim-bookworm
FROM ${BASE_IMAGE}

ARG TORCH_SPEC="torch==2.13.0"
ARG TORCH_INDEX="https://download.pytorch.org/whl/cpu"
ENV PYTHONUNBUFFERED=1 \
    MUJOCO_GL=egl \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# EGL for MuJoCo's offscreen renderer.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgles2 libgl1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/skillshot
# Wheels dropped into ./wheels (e.g. a local torch build) are used before any index.
COPY wheels* /opt/wheels/
COPY pyproject.toml constraints.txt README.md ./
COPY shared ./shared
COPY sim ./sim
COPY services ./services
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --find-links /opt/wheels --extra-index-url "${TORCH_INDEX}" \
       "${TORCH_SPEC}" \
    && /opt/venv/bin/pip install --no-cache-dir --find-links /opt/wheels -c constraints.txt .
ENV PATH=/opt/venv/bin:$PATH

ENTRYPOINT ["skillshot"]
CMD ["--help"]
