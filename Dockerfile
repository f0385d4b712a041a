FROM python:3.11-slim
# libegl1 and Mesa's drivers: MuJoCo renders the policy videos offscreen (MUJOCO_GL=egl).
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    libegl1 libgl1-mesa-dri && rm -rf /var/lib/apt/lists/*
WORKDIR /app
# Exactly the locked versions, checked against their hashes (torch is the CPU build from
# PyTorch's index), then the project itself, which adds nothing.
COPY requirements.lock ./
RUN pip install --no-cache-dir --require-hashes --no-deps -r requirements.lock \
    --extra-index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md ./
COPY core core
COPY workers workers
COPY service service
COPY migrations migrations
RUN pip install --no-cache-dir --no-deps --no-build-isolation .
# `metarl doctor` and /health compare the installed packages with this lock.
ENV METARL_DATA_DIR=/data METARL_LOCK_FILE=/app/requirements.lock RAY_worker_niceness=0 \
    MUJOCO_GL=egl
EXPOSE 8000
CMD ["metarl", "serve", "--host", "0.0.0.0", "--port", "8000"]
