# The slamdesk app: API + dashboard + job worker in one process, data in /data.
FROM node:20-bookworm-slim AS dashboard
WORKDIR /src
COPY package.json package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend frontend
RUN npm run build

FROM python:3.11-slim-bookworm
RUN apt-get update && apt-get install -y --no-install-recommends libusb-1.0-0 libgl1 libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY requirements.lock pyproject.toml README.md ./
RUN pip install --no-cache-dir -r requirements.lock
COPY backend backend
COPY --from=dashboard /src/backend/slamdesk/static backend/slamdesk/static
RUN pip install --no-cache-dir --no-deps .
# the numba kernels compiled into their cache in the image, so that the first job does not spend a
# minute compiling them (numba compiles again where the host's CPU differs from the builder's)
COPY scripts/compile_kernels.py scripts/
RUN python scripts/compile_kernels.py
ENV SLAMDESK_DATA=/data
VOLUME /data
EXPOSE 8000
CMD ["slamdesk", "serve", "--host", "0.0.0.0", "--port", "8000"]
