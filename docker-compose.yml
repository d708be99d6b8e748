# The slamdesk stack. `docker compose up` runs the app (API, dashboard and its job worker in one
# process) on a data volume with SQLite. `docker compose --profile postgres up` adds PostgreSQL
# and a separate worker; the app and the worker both take the database from
# SLAMDESK_DATABASE_URL (in .env, see docs/security.md), so they never use different ones.
# `docker compose --profile cluster up db objects cluster-api cluster-worker` runs the cluster instead
# (docs/cluster.md): PostgreSQL, the API handing jobs to the task queue in it (procrastinate),
# SLAMDESK_WORKERS workers (default 3) taking them, and SeaweedFS as the S3 object store through
# which they share the files (each container's own folder is its cache; S3_KEY and S3_SECRET in .env).
#
# The app listens on all of the container's addresses, so it refuses to start without a user:
#   docker compose run --rm app slamdesk users add admin --role admin
x-database: &database
  SLAMDESK_DATA: /data
  SLAMDESK_DATABASE_URL: ${SLAMDESK_DATABASE_URL:-}

x-cluster: &cluster
  SLAMDESK_DATA: /data
  SLAMDESK_DATABASE_URL: ${SLAMDESK_DATABASE_URL:-}
  SLAMDESK_OBJECTS: s3://slamdesk/data
  AWS_ENDPOINT_URL: http://objects:8333
  AWS_ACCESS_KEY_ID: ${S3_KEY:-}
  AWS_SECRET_ACCESS_KEY: ${S3_SECRET:-}
  AWS_DEFAULT_REGION: us-east-1

services:
  app:
    build: .
    ports: ["127.0.0.1:8000:8000"]
    volumes: ["slamdesk-data:/data"]
    environment: *database
    restart: unless-stopped

  worker:
    # An extra worker for a shared server; jobs are claimed atomically in the database and each
    # stage's commit is fenced to the worker that owns the job.
    profiles: ["postgres"]
    build: .
    command: ["slamdesk", "worker"]
    volumes: ["slamdesk-data:/data"]
    environment: *database
    depends_on: [db]
    restart: unless-stopped

  cluster-api:
    profiles: ["cluster"]
    build: .
    command: ["slamdesk", "serve", "--host", "0.0.0.0", "--cluster", "--no-viewer"]
    ports: ["127.0.0.1:8000:8000"]
    volumes: ["slamdesk-data:/data"]
    environment: *cluster
    depends_on: [db, objects]
    restart: unless-stopped

  cluster-worker:
    profiles: ["cluster"]
    build: .
    command: ["slamdesk", "worker", "--cluster"]
    deploy:
      replicas: ${SLAMDESK_WORKERS:-3}
    environment: *cluster  # no shared volume: the files come through the object store
    depends_on: [db, objects]
    restart: unless-stopped

  objects:
    profiles: ["cluster"]
    image: chrislusf/seaweedfs:4.53
    # its one access key: copy deploy/s3.json.example to deploy/s3.json and fill in S3_KEY and S3_SECRET
    command: ["server", "-dir=/data", "-s3", "-s3.config=/etc/seaweedfs/s3.json"]
    volumes: ["slamdesk-objects:/data", "./deploy/s3.json:/etc/seaweedfs/s3.json:ro"]

  db:
    profiles: ["postgres", "cluster"]
    image: postgres:16
    environment:
      POSTGRES_USER: slamdesk
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-}
      POSTGRES_DB: slamdesk
    volumes: ["slamdesk-pg:/var/lib/postgresql/data"]

volumes:
  slamdesk-data:
  slamdesk-pg:
  slamdesk-objects:
