# AVNav Lab: API + dashboard, a worker, or a Ray node (same image, different command).
#   docker build -t avnav .                                  # CPU
#   docker build -t avnav:cuda --build-arg TORCH_INDEX=https://download.pytorch.org/whl/cu124 .
# Installed as the README's `make setup` does: torch first, then the project.

FROM node:20-slim AS dashboard
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
ENV PYTHONUNBUFFERED=1 \
    AVNAV_DATABASE_URL=sqlite:////data/experiments.db \
    AVNAV_RUNS=/data/runs \
    AVNAV_CACHE=/data/cache
RUN apt-get update && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
RUN pip install --no-cache-dir torch==2.13.0 --index-url ${TORCH_INDEX}
COPY pyproject.toml README.md ./
COPY trainer/ trainer/
COPY backend/ backend/
RUN pip install --no-cache-dir -e '.[ray]'
COPY --from=dashboard /src/frontend/dist frontend/dist
EXPOSE 8000 8080
CMD ["avnav", "serve", "--host", "0.0.0.0", "--port", "8000"]
