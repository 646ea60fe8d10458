#!/usr/bin/env python3
"""docs/benchmarks.md from the measurements scripts/bench.sh leaves in out/bench/.

    python scripts/bench/report.py machine            # JSON: CPU, cores, RAM, load, commit
    python scripts/bench/report.py markdown OUT_DIR   # the document, on stdout
    python scripts/bench/report.py markdown OUT_DIR docs/benchmarks.md decode   # that document with
                                                      # only the decode section rewritten
"""

import json
import os
import platform
import re
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def machine():
    cpu = "unknown"
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
    mem_kb = int(re.search(r"MemTotal:\s+(\d+)", Path("/proc/meminfo").read_text()).group(1))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    return {
        "cpu": cpu, "cores": os.cpu_count(), "ram_gib": round(mem_kb / 2**20, 1),
        "load": Path("/proc/loadavg").read_text().split()[:3], "kernel": platform.release(),
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit + ("+changes" if dirty else ""), "python": platform.python_version(),
    }


class Results:
    def __init__(self, out):
        self.out = Path(out)

    def has(self, name):
        return (self.out / f"{name}.out").exists()

    def text(self, name, ext="out"):
        p = self.out / f"{name}.{ext}"
        return p.read_text() if p.exists() else ""

    def json(self, name):
        """The last JSON line of the measurement's stdout, or None."""
        for line in reversed(self.text(name).splitlines()):
            line = line.strip()
            if line.startswith("{"):
                try:
                    return json.loads(line)
                except json.JSONDecodeError:
                    pass
        whole = self.text(name).strip()
        if whole.startswith("{"):
            try:
                return json.loads(whole)
            except json.JSONDecodeError:
                return None
        return None

    def cmd(self, name):
        c = self.text(name, "cmd").strip()
        return c.replace(str(ROOT) + "/", "")

    def load(self, name):
        lines = self.text(name, "load").split("\n")
        return " → ".join(line.split()[0] for line in lines if line.strip())

    def wall(self, name):
        t = self.text(name, "wall").strip()
        return float(t) if t else float("nan")

    def time_v(self, name, field):
        m = re.search(re.escape(field) + r":\s*([\d.:]+)", self.text(name, "err"))
        return m.group(1) if m else None

    def cpu_s(self, name):
        """The measurement's CPU seconds, user + system (`/usr/bin/time -v`); NaN where not recorded."""
        return sum(float(self.time_v(name, f) or "nan") for f in ("User time (seconds)", "System time (seconds)"))

    def footer(self, name):
        return f"`{self.cmd(name)}` (load average 1-min {self.load(name)}, {self.wall(name):.0f} s wall)"


def ms(s):
    return f"{s * 1e3:.2f} ms" if s < 10 else f"{s:.1f} s"


def decode_section(r, lines):
    if not (r.json("decode_10k") or r.json("decode_49k") or r.json("decode_rust_49k")):
        return
    lines += ["## Decode: sdfm vs PyTorch vs the bandwidth floor", "",
              "z_id cached; blendweights → vertices + albedo (both heads: `FaceModel.decode` from Python), and the "
              "geometry-only slider path (`FaceDecoder.vertices`). The PyTorch side is the same network and weights, "
              "loaded from the same model file by `scripts/bench/torch_reference.py` (plain `torch.nn`, eager, "
              "`inference_mode`), in the same process on the same libtorch and thread count, alternated with sdfm. "
              "Before timing, the script checks both decode the same vertices and albedo (max |diff| below). "
              "Floor, from rates measured in the same run: for one frame the decoder's weight bytes (E_exp + D) ÷ read "
              "bandwidth (`sdfm.bench.read_bandwidth` on a buffer as large as those weights, so it sees the same cache "
              "level: this CPU reports a 300 MiB L3); for 1,000 frames the larger of (weights + output written once) ÷ "
              "bandwidth and the heads' GEMM FLOPs ÷ this libtorch's best GEMM rate (`torch.mm` 1024², same run), "
              "since a batched decode is compute-bound. Times are medians; the floor ratios are best ÷ floor (the rates "
              "are best-of-N too).", ""]
    lines += ["| vertices | frames | sdfm full | PyTorch full | sdfm / PyTorch | sdfm geometry | PyTorch geometry | floor | sdfm / floor | PyTorch / floor |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name in ("decode_10k", "decode_49k"):
        d = r.json(name)
        if not d:
            continue
        for row in d["rows"]:
            t = row["timings"]
            lines.append(f"| {d['vertices']:,} | {row['frames']:,} | {ms(t['sdfm']['median_s'])} | {ms(t['torch']['median_s'])} | "
                         f"**{row['sdfm_over_torch']:.2f}** | {ms(t['sdfm_geometry']['median_s'])} | {ms(t['torch_geometry']['median_s'])} | "
                         f"{ms(row['floor_s'])} | **{row['sdfm_over_floor']:.2f}** | {row['torch_over_floor']:.2f} |")
        c = d.get("check", {})
        diffs = ", ".join(f"{k} {v:.1e}" for k, v in c.get("max_abs_diff", {}).items())
        notes.append(f"- {d['vertices']:,} vertices: {d['rows'][0]['weight_bytes'] / 1e6:.0f} MB of decoder weights, {d['threads']} threads, "
                     f"read bandwidth {d['read_bandwidth'] / 1e9:.1f} GB/s on a buffer of the weights' size ({d.get('dram_bandwidth', float('nan')) / 1e9:.1f} GB/s on 1 GiB), GEMM {d['gemm_flops'] / 1e9:.1f} GFLOP/s; "
                     f"max |sdfm − PyTorch|: {diffs} (tolerance {c.get('atol', float('nan')):.2g} mm); {r.footer(name)}")
    lines += [""] + notes + [""]
    reuse = [(d, row) for d in (r.json("decode_10k"), r.json("decode_49k")) if d for row in d["rows"] if "sdfm_reuse" in row["timings"]]
    if reuse:
        lines += ["Output buffers: `FaceModel.decode(z, b)` returns new arrays, whose pages the kernel faults in while the GEMM first "
                  "writes them; `FaceModel.decode(z, b, out=(vertices, albedo))` writes into arrays the caller keeps from batch to "
                  "batch. Beside them, the heads' bare GEMMs alone (`torch.mm` of (frames × w) @ (w × 3V) per head, same shapes, same "
                  "run) into a fresh tensor and into a preallocated one (`out=`): the cost of the output's first touch, and libtorch's "
                  "own GEMM of these shapes (a batch decode runs it; one frame runs sdfm's host GEMV instead, one pass over the "
                  "weights). Medians; ratios best ÷ best.", "",
                  "| vertices | frames | sdfm fresh | sdfm `out=` | `torch.mm` fresh | `torch.mm` `out=` | floor | sdfm fresh / floor | sdfm `out=` / floor | sdfm `out=` / `torch.mm` `out=` |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for d, row in reuse:
            t = row["timings"]
            lines.append(f"| {d['vertices']:,} | {row['frames']:,} | {ms(t['sdfm']['median_s'])} | {ms(t['sdfm_reuse']['median_s'])} | "
                         f"{ms(t['mm_fresh']['median_s'])} | {ms(t['mm_out']['median_s'])} | {ms(row['floor_s'])} | {row['sdfm_over_floor']:.2f} | "
                         f"**{row['sdfm_reuse_over_floor']:.2f}** | {row['sdfm_reuse_over_mm_out']:.2f} |")
        lines += [""]
    d = r.json("decode_rust_49k")
    if d:
        row = d["rows"][0]
        lines += [f"Rust alone (`sdfm model bench`, untrained weights, no Python): geometry-only {ms(row['geometry']['median_s'])}, "
                  f"with albedo {ms(row['full']['median_s'])} at {d['vertices']:,} vertices; geometry-head floor "
                  f"{ms(row['floor_s'])} at {d['read_bandwidth'] / 1e9:.1f} GB/s. {r.footer('decode_rust_49k')}", ""]


def blender_section(r, lines):
    d = r.json("blender_49k")
    if not d:
        return
    lines += ["## Slider → mesh in Blender", "",
              f"Headless Blender {d['blender']} (the `bpy` module), {d['vertices']:,} vertices, {d['expressions']} sliders. "
              "sdfm: one slider property change → the add-on's RNA update (`face.update`: decode, write decoded − rest "
              "into the mesh's `.sdfm_offset` attribute, which the \"sdfm Live\" Geometry Nodes modifier adds, `mesh.update()`) → "
              "`view_layer.update()` (depsgraph evaluation, the modifier and the add-on's depsgraph "
              f"handler included). Baseline: a copy of the same mesh with {d['shape_keys']} linear shape keys (the add-on's "
              "own bake, `bake.to_shape_keys`), one key value change → `view_layer.update()`. Best of "
              f"{d['rounds']} alternated rounds of {d['updates']} updates each. Goal: ≥ 60 updates/s.", "",
              "| path | updates/s |", "|---|---|",
              f"| sdfm slider → mesh (real update path) | **{d['slider_updates_per_s']:.1f}** |",
              f"| Blender shape keys ({d['shape_keys']}) | {d['shape_key_updates_per_s']:.1f} |",
              f"| ratio sdfm / shape keys | {d['slider_over_shape_keys']:.2f} |",
              f"| decode alone (`FaceDecoder.vertices`) | {d['decode_per_s']:.1f} |",
              f"| mesh write alone (`face.write_vertices`) | {d['write_per_s']:.1f} |", "",
              f"{d['threads']} threads; {r.footer('blender_49k')}", ""]


def train_section(r, lines):
    d = r.json("train_10k")
    if not d:
        return
    lines += ["## Training: sdfm vs PyTorch eager", "",
              f"The same model (paper sizes: n_id 32, n_exp 256, decoder 256-256-128, encoders with 4 residual layers), data "
              f"({d['train_samples']} training samples of {d['vertices']:,} vertices from `sdfm synth`, "
              f"{'with' if d['has_albedo'] else 'without'} albedo) and batch size ({d['batch_size']}), {d['steps']} steps each. "
              "sdfm: `sdfm.model.train` timed from its progress callback; PyTorch: the same loop "
              "(`torch_reference.torch_train_steps`: memory-mapped rows, identity input, reparametrisation, L1 + ramped KL, "
              "`torch.optim.Adam`) in the same process. First step of each not timed. Goal: ≥ 1.1× PyTorch.", "",
              "| | samples/s |", "|---|---|",
              f"| sdfm | {d['sdfm_samples_per_s']:.1f} |", f"| PyTorch eager | {d['torch_samples_per_s']:.1f} |",
              f"| ratio sdfm / PyTorch | **{d['sdfm_over_torch']:.2f}** |", "",
              f"Rounds (samples/s): sdfm {', '.join(f'{x:.1f}' for x in d['sdfm_rounds'])}; PyTorch {', '.join(f'{x:.1f}' for x in d['torch_rounds'])}.", ""]
    if d.get("sdfm_profile"):
        lines += ["Where the time goes (one epoch of each under `torch.profiler`, which also sees sdfm's ops: same libtorch, "
                  "same thread; self CPU seconds, calls; sdfm's epoch includes its end-of-training validation):", "",
                  "| sdfm op | s | calls | PyTorch op | s | calls |", "|---|---|---|---|---|---|"]
        for a, b in zip(d["sdfm_profile"], d["torch_profile"]):
            lines.append(f"| {a[0]} | {a[1]:.2f} | {a[2]} | {b[0]} | {b[1]:.2f} | {b[2]} |")
    lines += ["",
              f"{d['threads']} threads; {r.footer('train_10k')}", ""]


def paper_section(r, lines):
    s, t = r.json("paper_synth"), r.json("paper_train")
    if not (s or t):
        return
    lines += ["## Paper scale", ""]
    if s:
        lines += [f"Dataset: `sdfm synth` with 224 subjects × 24 shapes (neutral + 23 expressions) + 17 × 430 dynamic frames at "
                  f"~49k vertices, no textures: {s['static_samples'] + s['dynamic_frames']} samples, {s.get('bytes', 0) / 1e9:.2f} GB, "
                  f"written in {r.time_v('paper_synth', 'Elapsed (wall clock) time (h:mm:ss or m:ss)')} "
                  f"(peak RSS {int(r.time_v('paper_synth', 'Maximum resident set size (kbytes)') or 0) / 2**20:.2f} GiB). "
                  f"{r.footer('paper_synth')}", ""]
    if t:
        peak = int(r.time_v("paper_train", "Maximum resident set size (kbytes)") or t["peak_rss_kb"])
        lines += [f"Training (`sdfm.model.train`, batch {t['batch_size']}, {t['threads']} threads), cancelled after "
                  f"{t['cancelled_after_steps']} of {t['steps_per_epoch']} steps of the first epoch; the epoch time is "
                  "extrapolated from the timed steps:", "",
                  "| | |", "|---|---|",
                  f"| start-up (open + normalisation pass over the data + model) | {t['startup_s']:.1f} s |",
                  f"| time per step | {t['step_s']:.2f} s ({t['samples_per_s']:.1f} samples/s) |",
                  f"| time per epoch (extrapolated) | **{t['epoch_estimate_s'] / 60:.1f} min** |",
                  f"| peak RSS (`/usr/bin/time -v`) | **{peak / 2**20:.2f} GiB** (limit 24 GB) |",
                  f"| at the end: anonymous / file-backed (mapped dataset pages) | {t['rss_anon_kb'] / 2**20:.2f} / {t['rss_file_kb'] / 2**20:.2f} GiB |",
                  "", f"{r.footer('paper_train')}. The dataset was deleted afterwards.", ""]


def texture_section(r, lines):
    text = r.text("texture_1024")
    m = re.search(r"([\d.]+) s per texture \(bilinear alone ([\d.]+) s", text)
    if not m:
        return
    cpu = r.cpu_s("texture_1024")
    reps = int(re.search(r"--reps (\d+)", r.cmd("texture_1024")).group(1))
    lines += ["## Super-resolution", "",
              f"`{text.strip()}`", "",
              f"Goal ≤ 1 s per 1024² texture on 2 cores: **{float(m.group(1)):.2f} s** wall (median) on the loaded machine. "
              f"CPU time of the whole process (start-up, 1 warm-up + {reps} timed textures, the bilinear runs): {cpu:.1f} s, i.e. "
              f"at most {cpu / (reps + 1):.2f} CPU-seconds per texture, which on 2 idle cores is ≈ {cpu / (reps + 1) / 2:.2f}–{cpu / (reps + 1):.2f} s wall. "
              f"{r.footer('texture_1024')}", ""]


def data_section(r, lines):
    rows = []
    for name, what in (("synth_50x10k", "synth: 50 subjects × 24 shapes, 10k vertices, 256² textures"),
                       ("synth_8x10k_dyn", "synth: 8 subjects × 24 shapes + 2 × 200 dynamic frames, 10k vertices"),
                       ("import_8x10k_dyn", "import: `dataset build` of the row above exported to OBJ folders (`sdfm dataset export`): OBJ parse, stabilisation, blendweight fit"),
                       ("paper_synth", "synth: paper scale (224 × 24 + 17 × 430, 49k vertices, per-vertex albedo, no textures)")):
        if not r.has(name):
            continue
        j = r.json(name) or {}
        wall = r.wall(name)
        samples = j["static_samples"] + j["dynamic_frames"] if "static_samples" in j else None
        if samples is None:
            m = re.search(r"(\d+) samples", r.text(name))
            samples = int(m.group(1)) if m else None
        mb = j.get("bytes", 0) / 1e6 if j.get("bytes") else None
        rate = f"{samples / wall:.1f} samples/s" if samples else "?"
        if mb:
            rate += f", {mb / wall:.1f} MB/s written"
        cpu = r.cpu_s(name)
        rate += f" ({samples / cpu:.1f} samples per CPU second)" if samples else ""
        rows.append(f"| {what} | {samples or '?'} | {wall:.1f} s | {cpu:.1f} s | {rate} | `{r.cmd(name).replace('/usr/bin/time -v ', '')}` | {r.load(name)} |")
    if rows:
        lines += ["## Data throughput", "", "| what | samples | wall | CPU (user + sys) | throughput | command | load |", "|---|---|---|---|---|---|---|"] + rows + [""]
    d = r.json("obj_parse_49k")
    if d:
        if not rows:
            lines += ["## Data throughput", ""]
        lines += [f"OBJ import at {d['vertices']:,} vertices ({d['files']} generated OBJs of {d['file_mb']:.1f} MB: `v x y z`, `vt`, quad "
                  f"`f v/vt …` faces, as face scans are written), against reading the same bytes in the same run, on 1 and "
                  f"{d['threads']} threads (best of two alternated rounds). CPU is this process's user + system time: on a shared "
                  "machine, wall-time rates fall with the load while CPU per shape mostly does not.", "",
                  "| what | shapes/s | MB/s | CPU per shape |", "|---|---|---|---|"]
        for row in d["rows"]:
            lines.append(f"| {row['what']} | {row['shapes_per_s']:.1f} | {row['mb_per_s']:.0f} | {row['cpu_s'] * 1e3 / row['shapes']:.1f} ms |")
        cold = d.get("cold_parse_over_cold_read")
        lines += ["", f"Read + parse on {d['threads']} threads vs 1: **{d['parse_speedup']:.2f}×**; at {100 * d['parse_over_page_cache_read']:.0f} % of the "
                  f"page-cache read rate" + (f", {100 * cold:.0f} % of the cold read rate (pages evicted with `dd iflag=nocache`)" if cold else "")
                  + f". Whole `dataset build` on {d['threads']} threads vs 1: {d['build_speedup']:.2f}×. {r.footer('obj_parse_49k')}", ""]


def checksum_section(r, lines):
    c = r.json("checksum_1g")
    if not c:
        return
    lines += ["## Whole-file checksum", "",
              f"What checking `file_crc32` (every byte of the file, docs/model-format.md) adds to opening a {c['bytes'] / 1e9:.2f} GB dataset "
              "(`sdfm synth` output) that is in the page cache — the case where the read is fastest, so the check weighs most. "
              "`TensorFile::read` (training, evaluation) hashes each 4 MB piece on a second thread while the next is read; "
              "`TensorFile::open` (mapped: `dataset info`, export) hashes the mapping's pieces in parallel, which is what reads the pages. "
              "Baselines: the same bytes read into a buffer allocated as `TensorFile::read` allocates it (what it did before the "
              "checksum), and a plain mapping with one byte of every page touched (the least any pass over it costs; before the "
              f"checksum `open` touched no data at all). {c['plain_read']['runs']} alternated rounds; best (median).", "",
              "| open | plain | checked | checked ÷ plain |", "|---|---|---|---|",
              f"| read into memory | {ms(c['plain_read']['best_s'])} ({ms(c['plain_read']['median_s'])}) | {ms(c['checked_read']['best_s'])} ({ms(c['checked_read']['median_s'])}) | **{c['read_ratio']:.3f}** |",
              f"| mapped, then every page touched | {ms(c['plain_map']['best_s'])} ({ms(c['plain_map']['median_s'])}) | {ms(c['checked_map']['best_s'])} ({ms(c['checked_map']['median_s'])}) | **{c['map_ratio']:.3f}** |",
              "", f"Goal: under 5 % over the read itself (ratio < 1.05): the read-into-memory row, best "
              f"{c['read_ratio']:.3f}, median {c['checked_read']['median_s'] / c['plain_read']['median_s']:.3f}. A mapped open "
              f"(`sdfm dataset info`, export, Blender's model loads) now reads the file once: "
              f"+{(c['checked_map']['best_s'] - c['plain_map']['best_s']) / (c['bytes'] / 1e9):.2f} s per GB here. {r.footer('checksum_1g')}", ""]


SECTIONS = {"decode": decode_section, "blender": blender_section, "train": train_section,
            "paper": paper_section, "texture": texture_section, "data": data_section, "checksum": checksum_section}


def header(m):
    return ["# Benchmarks", "",
            "Written by `bash scripts/bench.sh` (sections: `--only decode blender train texture data paper checksum`); raw outputs "
            "in `out/bench/`. **The machine is shared** with other engineers' builds and tests, so absolute numbers move "
            "with its load: every comparison below is a ratio of two measurements taken side by side in the same run, and "
            "each section records the 1-minute load average before → after it.", "",
            "## Machine", "",
            f"- CPU: {m.get('cpu')}, {m.get('cores')} cores; RAM {m.get('ram_gib')} GiB; Linux {m.get('kernel')}; Python {m.get('python')}",
            "- threads: libtorch's default (one per core) unless a section says otherwise; everything ran under `nice -n 10`; "
            "each section names the date, commit and load of the run that measured it", ""]


def render(r, m, names):
    """{section name: its lines} for the sections whose results are in the run (with the run's date and commit)."""
    stamp = f"Measured {m.get('date')}, commit {m.get('commit')}, load average at the run's start {' '.join(m.get('load', []))}."
    rendered = {}
    for name in names:
        lines = []
        SECTIONS[name](r, lines)
        if lines:
            rendered[name] = lines[:2] + [stamp, ""] + lines[2:]
    return rendered


def blocks(text):
    """The document split at its level-2 headings: [(heading or None for the preamble, lines)]."""
    out = [(None, [])]
    for line in text.splitlines():
        if line.startswith("## "):
            out.append((line, []))
        out[-1][1].append(line)
    return out


def markdown(out, only=None, previous=""):
    """The whole document; with `only`, those sections replace theirs in `previous` and the rest stay."""
    r = Results(out)
    m = json.loads(r.text("machine", "json") or "{}")
    notes = ROOT / "scripts" / "bench" / "notes.md"
    notes_lines = [notes.read_text().rstrip(), ""] if notes.exists() else []
    if not only or not previous.strip():
        lines = header(m)
        for section in render(r, m, list(SECTIONS)).values():
            lines += section
        return "\n".join(lines + notes_lines).rstrip() + "\n"
    rendered = render(r, m, only)
    for name in only:
        if name not in rendered:
            print(f"report.py: no results for section {name!r} in {out}; its old text stays", file=sys.stderr)
    parts = blocks(previous)
    by_heading = {lines[0]: lines for _, lines in rendered.items()}
    placed = set()
    for i, (heading, _) in enumerate(parts):
        if heading in by_heading:
            parts[i] = (heading, by_heading[heading])
            placed.add(heading)
    # A section the document lacks goes before the hand-written notes ("## Goals…"), or last.
    new = [(h, lines) for h, lines in by_heading.items() if h not in placed]
    if new:
        at = next((i for i, (h, _) in enumerate(parts) if h and h.startswith("## Goals")), len(parts))
        parts[at:at] = new
    return "\n".join(line for _, lines in parts for line in lines).rstrip() + "\n"


if __name__ == "__main__":
    if sys.argv[1] == "machine":
        print(json.dumps(machine()))
    else:
        # markdown OUT_DIR [PREVIOUS_DOC SECTION...]: with sections, only those are rewritten.
        previous = Path(sys.argv[3]).read_text() if len(sys.argv) > 3 and Path(sys.argv[3]).exists() else ""
        print(markdown(sys.argv[2], only=sys.argv[4:] or None, previous=previous), end="")
