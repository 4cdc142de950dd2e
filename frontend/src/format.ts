// Number and time formatting shared by the tables.

export function pct(v: number | null | undefined, digits = 1): string {
  return v === null || v === undefined || !Number.isFinite(v) ? "—" : `${(100 * v).toFixed(digits)}`;
}

export function num(v: number | null | undefined, digits = 2): string {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(2);
  return v.toFixed(digits);
}

export function int(v: number | null | undefined): string {
  return v === null || v === undefined || !Number.isFinite(v) ? "—" : Math.round(v).toLocaleString("en-US");
}

export function duration(seconds: number | null | undefined): string {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds)) return "—";
  if (seconds > 0 && seconds < 1) return "< 1s";
  const s = Math.max(0, Math.round(seconds));
  if (s < 60) return `${s}s`;
  const m = Math.floor(s / 60);
  if (m < 60) return `${m}m ${s % 60}s`;
  const hrs = Math.floor(m / 60);
  if (hrs < 48) return `${hrs}h ${m % 60}m`;
  return `${Math.floor(hrs / 24)}d ${hrs % 24}h`;
}

export function date(iso: string | null | undefined): string {
  if (!iso) return "—";
  // The API's timestamps are naive UTC.
  const d = new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(iso) ? iso : `${iso}Z`);
  return Number.isNaN(d.getTime()) ? iso : d.toLocaleString();
}

/** "42.1 ± 3.0" (already in %); "—" for a metric not measured (null: a run trained elsewhere
 * without SNA, say), never "NaN" or "null". */
export function meanPm(mean: number | null | undefined, half: number | null | undefined, digits = 1): string {
  if (mean === null || mean === undefined || !Number.isFinite(mean)) return "—";
  const pm = half === null || half === undefined || !Number.isFinite(half) ? "—" : half.toFixed(digits);
  return `${mean.toFixed(digits)} ± ${pm}`;
}
