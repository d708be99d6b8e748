# The slamdesk stack. `docker compose up` runs the app (API, dashboard and its job worker in one
# process) on a data volume with SQLite. `docker compose --profile postgres up` adds PostgreSQL
# and points the app and a separate worker at it.
services:
  app:
    build: .
    ports: ["127.0.0.1:8000:8000"]
    volumes: ["slamdesk-data:/data"]
    environment:
      SLAMDESK_DATA: /data
      SLAMDESK_DATABASE_URL: ${SLAMDESK_DATABASE_URL:-}
    restart: unless-stopped

  worker:
    # An extra worker for a shared server; jobs are claimed atomically in the database.
    profiles: ["postgres"]
    build: .
    command: ["slamdesk", "worker"]
    volumes: ["slamdesk-data:/data"]
    environment:
      SLAMDESK_DATA: /data
      SLAMDESK_DATABASE_URL: postgresql+psycopg://slamdesk:slamdesk@db:5432/slamdesk
    depends_on: [db]
    restart: unless-stopped

  db:
    profiles: ["postgres"]
    image: postgres:16
    environment:
      POSTGRES_USER: slamdesk
      POSTGRES_PASSWORD: slamdesk
      POSTGRES_DB: slamdesk
    volumes: ["slamdesk-pg:/var/lib/postgresql/data"]

volumes:
  slamdesk-data:
  slamdesk-pg:
