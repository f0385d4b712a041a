FROM python:3.11-slim
# libegl1 and Mesa's drivers: MuJoCo renders the policy videos offscreen (MUJOCO_GL=egl).
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    libegl1 libgl1-mesa-dri && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml constraints.txt README.md ./
COPY core core
COPY workers workers
COPY service service
COPY migrations migrations
# The CPU build of torch; a bare `torch` requirement would pull the CUDA one.
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu \
    && pip install --no-cache-dir -c constraints.txt ".[postgres]"
ENV METARL_DATA_DIR=/data RAY_worker_niceness=0 MUJOCO_GL=egl
EXPOSE 8000
CMD ["metarl", "serve", "--host", "0.0.0.0", "--port", "8000"]
