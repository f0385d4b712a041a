# The service on a small Ray cluster: the API + worker pool (the Ray driver), a Ray head and
# one Ray worker node, all from the same image. `docker compose --profile postgres up`
# puts the database in PostgreSQL instead of the SQLite file on the data volume.
x-image: &image
  build: .
  image: metarl:latest
  shm_size: "2gb"  # Ray's object store lives in /dev/shm

services:
  ray-head:
    <<: *image
    command: ["ray", "start", "--head", "--port=6379", "--num-cpus=0", "--include-dashboard=false", "--block"]

  ray-worker:
    <<: *image
    command: ["ray", "start", "--address=ray-head:6379", "--block"]
    depends_on: [ray-head]
    deploy:
      replicas: 1

  api:
    <<: *image
    command: ["metarl", "serve", "--host", "0.0.0.0", "--port", "8000", "--data-dir", "/data"]
    environment:
      RAY_ADDRESS: "ray-head:6379"
      DATABASE_URL: "${DATABASE_URL:-}"
      METARL_API_TOKEN: "${METARL_API_TOKEN:-}"
      METARL_MAX_RUNNING: "1"
    ports: ["8000:8000"]
    volumes: ["metarl-data:/data"]
    depends_on: [ray-head, ray-worker]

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
