import { defineConfig } from "vite";
import { fileURLToPath } from "node:url";

const here = fileURLToPath(new URL(".", import.meta.url));

// FastAPI serves the build output from backend/slamdesk/static; `npm run dev` proxies the API.
export default defineConfig({
  root: here,
  base: "/",
  build: {
    outDir: fileURLToPath(new URL("../backend/slamdesk/static", import.meta.url)),
    emptyOutDir: true,
  },
  server: { proxy: { "/api": "http://127.0.0.1:8000" } },
});
