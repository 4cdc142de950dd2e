# A team server: the API and dashboard, N workers, Postgres, one shared volume for runs.
#   AVNAV_TOKEN=... docker compose up -d --scale worker=4
# A Ray cluster in place of the workers (profile "ray": a head, Ray nodes, one avnav driver):
#   AVNAV_TOKEN=... RAY_AUTH_TOKEN=... docker compose --profile ray up -d --scale worker=0
# (on one host every Ray node offers all of its cores: a real cluster has a node per machine)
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
      # The viser viewer has no login: each browser tab is its own view, chosen through the API
      # (with the token); its websocket refuses other sites' pages and every connection without
      # a view key the API issued. Published so that the dashboard can embed it; set
      # AVNAV_ALLOWED_HOSTS to this server's name(s) so that a rebound DNS name is refused too.
      # Remove AVNAV_VIEWER_HOST to keep it in-container.
      AVNAV_VIEWER_HOST: "0.0.0.0"
    ports:
      - "8000:8000"
      - "8080:8080"
    restart: unless-stopped

  worker:
    <<: *avnav
    command: ["avnav", "worker", "--max-parallel", "1"]
    restart: unless-stopped
    stop_grace_period: 3m  # SIGTERM: running jobs checkpoint and go back in the queue

  # ---- profile "ray": each claimed run is a Ray task that reserves its RunConfig cpus/gpus.
  # Every Ray node is this image (the run's process is `python -m backend.child`) and mounts
  # the same runs volume at the same path; the database is the Postgres above.
  ray-head:
    <<: *avnav
    profiles: ["ray"]
    command: ["ray", "start", "--head", "--block", "--port", "6379",
              "--include-dashboard=false", "--disable-usage-stats"]
    environment: &ray-env
      <<: *env
      RAY_AUTH_TOKEN: "${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN, the token of the Ray cluster}"
    shm_size: 2gb  # Ray's object store lives in /dev/shm
    healthcheck:
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('localhost', 6379), 2)"]
      interval: 5s
      timeout: 5s
      retries: 20

  ray-node:
    <<: *avnav
    profiles: ["ray"]
    command: ["ray", "start", "--address", "ray-head:6379", "--block", "--disable-usage-stats"]
    environment: *ray-env
    shm_size: 2gb
    depends_on:
      postgres:
        condition: service_healthy
      ray-head:
        condition: service_healthy

  # A Ray driver must run on a node of the cluster: it joins as one with no CPUs of its own.
  # It depends on the nodes so that `docker compose stop` stops it first: its runs checkpoint
  # and go back in the queue before the nodes under them go away.
  ray-driver:
    <<: *avnav
    profiles: ["ray"]
    command: ["sh", "-c", "ray start --address ray-head:6379 --num-cpus 0 --disable-usage-stats
              && exec avnav worker --executor ray --ray-address ray-head:6379"]
    environment: *ray-env
    shm_size: 2gb
    depends_on:
      postgres:
        condition: service_healthy
      ray-head:
        condition: service_healthy
      ray-node:
        condition: service_started
    restart: unless-stopped
    stop_grace_period: 3m  # SIGTERM: the Ray tasks checkpoint and their runs are re-queued

volumes:
  pgdata:
  runs:
