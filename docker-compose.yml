# A team server: the API and dashboard, N workers, Postgres, one shared volume for runs.
#   AVNAV_TOKEN=... docker compose up -d --scale worker=4
x-avnav: &avnav
  build: .
  image: avnav-lab
  environment: &env
    AVNAV_DATABASE_URL: postgresql+psycopg://avnav:avnav@postgres:5432/avnav
    AVNAV_RUNS: /data/runs
    AVNAV_CACHE: /data/cache
    AVNAV_TOKEN: "${AVNAV_TOKEN:?set AVNAV_TOKEN, the API listens beyond loopback}"
  volumes:
    - runs:/data
  depends_on:
    postgres:
      condition: service_healthy

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: avnav
      POSTGRES_PASSWORD: avnav
      POSTGRES_DB: avnav
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U avnav -d avnav"]
      interval: 5s
      timeout: 5s
      retries: 10

  api:
    <<: *avnav
    command: ["avnav", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *env
      AVNAV_VIEWER_PORT: "8080"
    ports:
      - "8000:8000"
      - "8080:8080"

  worker:
    <<: *avnav
    command: ["avnav", "worker", "--max-parallel", "1"]
    stop_grace_period: 3m  # SIGTERM: running jobs checkpoint and go back in the queue

volumes:
  pgdata:
  runs:
