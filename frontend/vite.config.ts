import { defineConfig } from "vitest/config";

// The FastAPI app serves dist/ at "/", so assets are referenced relative to the root.
// `npm run dev` proxies /api to a local `avnav serve` (port 8765 by default).
const env = (globalThis as { process?: { env: Record<string, string | undefined> } }).process?.env ?? {};
const api = env.AVNAV_API ?? "http://127.0.0.1:8765";

export default defineConfig({
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, target: "es2022" },
  // Host is kept (localhost:5173), so it matches the browser's Origin: the API refuses changes
  // whose Origin is not the host they were sent to (backend/api/guard.py).
  server: { proxy: { "/api": { target: api, changeOrigin: false } } },
  test: { include: ["tests/**/*.test.ts"], environment: "node" },
});
