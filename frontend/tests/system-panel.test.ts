// The run page's System panel: which system/* keys it charts, in what order, under what titles.
import { describe, expect, it } from "vitest";
import { machineText, systemKeys, systemTitle } from "../src/system-panel";

describe("system panel", () => {
  it("charts only system keys: the process first, then the machine, disks and each GPU", () => {
    const logged = ["loss/value", "system/gpu1/util", "system/disk_free_gb", "system/gpu0/temp_c", "system/gpu0/util", "system/cpu_percent", "system/rss_mb", "perf/fps", "system/load_1m", "system/new"];
    expect(systemKeys(logged)).toEqual(["system/cpu_percent", "system/rss_mb", "system/load_1m", "system/disk_free_gb", "system/gpu0/util", "system/gpu0/temp_c", "system/gpu1/util", "system/new"]);
    expect(systemKeys(["train/return"])).toEqual([]);
  });

  it("titles a key with its unit, a GPU's with its index", () => {
    expect(systemTitle("system/rss_mb")).toBe("memory, RSS (MiB)");
    expect(systemTitle("system/gpu1/temp_c")).toBe("GPU 1 temperature (°C)");
    expect(systemTitle("system/something_new")).toBe("something_new");
  });

  it("says the machine in one line, with the flags that set the speed", () => {
    const text = machineText({ cpu_model: "AMD EPYC", cpu_family: "26", cpu_model_number: "2", cores: 2, memory_gb: 7.7, host: "box", cpu_flags: ["sse2", "avx2", "avx512_bf16"] });
    expect(text).toBe("AMD EPYC (family 26, model 2) · 2 cores · 7.7 GiB · on box · avx2 avx512_bf16");
    expect(machineText({})).toBe("unknown CPU");
  });
});
