# The service on a small Ray cluster, all from the same image: the API (no training), a worker
# pool (the Ray driver; scale it with --scale worker=N), a Ray head and a Ray worker node.
# `docker compose --profile postgres up` puts the database in PostgreSQL instead of the SQLite
# file on the shared data volume (pools on several machines need PostgreSQL).
#
# Ray runs with token authentication: every node and the pool need the same RAY_AUTH_TOKEN
# (`export RAY_AUTH_TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(32))')`),
# and no Ray port is published. An unauthenticated Ray is remote code execution for anyone
# who reaches it (CVE-2023-48022).
x-image: &image
  build: .
  image: metarl:latest
  shm_size: "2gb"  # Ray's object store lives in /dev/shm

x-ray-auth: &ray-auth
  RAY_AUTH_MODE: token
  RAY_AUTH_TOKEN: "${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN, the Ray cluster's shared token}"

services:
  ray-head:
    <<: *image
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=0", "--include-dashboard=false", "--block"]
    environment: *ray-auth

  ray-worker:
    <<: *image
    command: ["ray", "start", "--address=ray-head:6379", "--block"]
    environment: *ray-auth
    depends_on: [ray-head]
    deploy:
      replicas: 1

  api:
    <<: *image
    command: ["metarl", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data", "--no-workers"]
    environment:
      DATABASE_URL: "${DATABASE_URL:-}"
      # Published on a port: `metarl serve` refuses a non-loopback address without a token.
      # It is the admin key; add users with `docker compose run api metarl users add ...`.
      METARL_API_TOKEN: "${METARL_API_TOKEN:?set METARL_API_TOKEN, the admin key}"
      METARL_READ_AUTH: "${METARL_READ_AUTH:-false}"
      METARL_USER_QUOTA: "${METARL_USER_QUOTA:-}"
      # The names clients reach the API by, besides localhost (comma-separated).
      METARL_ALLOWED_HOSTS: "${METARL_ALLOWED_HOSTS:-}"
    ports: ["8000:8000"]
    volumes: ["metarl-data:/data"]

  worker:
    <<: *image
    command: ["metarl", "worker", "--data-dir", "/data"]
    restart: unless-stopped  # a worker that lost Ray exits; its experiments resume elsewhere
    environment:
      <<: *ray-auth
      RAY_ADDRESS: "ray-head:6379"
      DATABASE_URL: "${DATABASE_URL:-}"
      # As many experiments at once as the Ray nodes have room for, each with this many
      # rollout actors (1 CPU each); add nodes with --scale ray-worker=N.
      METARL_MAX_RUNNING: "${METARL_MAX_RUNNING:-auto}"
      METARL_ROLLOUT_WORKERS: "${METARL_ROLLOUT_WORKERS:-}"
    volumes: ["metarl-data:/data"]
    depends_on: [ray-head, ray-worker, api]

  postgres:
    profiles: ["postgres"]
    image: postgres:16
    environment:
      POSTGRES_USER: metarl
      POSTGRES_PASSWORD: metarl
      POSTGRES_DB: metarl
    volumes: ["postgres-data:/var/lib/postgresql/data"]

volumes:
  metarl-data:
  postgres-data:
