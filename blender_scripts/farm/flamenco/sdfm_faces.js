// SPDX-License-Identifier: MIT
// A Flamenco job type for a synthetic-face dataset (docs/synthetic-data.md, "Farms"). Copy this
// file into the `scripts/` folder beside flamenco-manager and restart it; "sdfm Faces" then shows
// among the job types. Each task renders a chunk of image numbers with one Blender start
// (blender_scripts/render_batch.py --tasks A-B; finished images are skipped, so a requeued task
// resumes); a last task writes manifest.jsonl and contact_sheet.png.

const JOB_TYPE = {
    label: "sdfm Faces",
    description: "Synthetic face images with ground truth (masks, landmarks, head pose) from an sdfm model",
    settings: [
        { key: "model", type: "string", subtype: "file_path", required: true, description: "the sdfm model file" },
        { key: "output_dir", type: "string", subtype: "dir_path", required: true, description: "the dataset folder" },
        { key: "sdfm_root", type: "string", subtype: "dir_path", required: true, description: "an sdfm checkout" },
        { key: "python", type: "string", default: "python", description: "a Python with bpy and sdfm on the workers" },
        { key: "count", type: "int32", default: 100, description: "images in the dataset" },
        { key: "chunk_size", type: "int32", default: 50, description: "images per task (one Blender start each)" },
        { key: "resolution", type: "int32", default: 512 },
        { key: "engine", type: "string", default: "CYCLES", choices: ["CYCLES", "WORKBENCH", "EEVEE"] },
        { key: "samples", type: "int32", default: 16 },
        { key: "vary", type: "string", default: "all", description: "drawn per image: pose, camera, light, all" },
        { key: "variety_seed", type: "int32", default: 0 },
        { key: "expressions", type: "string", default: "neutral,one-hot" },
    ],
};

// The image-number ranges ("1-50", "51-100", …) of `count` images in chunks of `size`.
function chunkRanges(count, size) {
    const ranges = [];
    for (let first = 1; first <= count; first += size) {
        ranges.push(`${first}-${Math.min(first + size - 1, count)}`);
    }
    return ranges;
}

function renderBatch(settings, extra) {
    return author.Command("exec", {
        exe: settings.python,
        args: [
            path.join(settings.sdfm_root, "blender_scripts", "render_batch.py"),
            "--model", settings.model, "--out", settings.output_dir,
            "--count", String(settings.count), "--expressions", settings.expressions,
            "--resolution", String(settings.resolution), "--engine", settings.engine,
            "--samples", String(settings.samples), "--vary", settings.vary,
            "--variety-seed", String(settings.variety_seed),
        ].concat(extra),
    });
}

function compileJob(job) {
    const settings = job.settings;
    if (settings.count < 1 || settings.chunk_size < 1) {
        throw `sdfm Faces: count (${settings.count}) and chunk_size (${settings.chunk_size}) must be at least 1`;
    }
    const renders = [];
    for (const range of chunkRanges(settings.count, settings.chunk_size)) {
        const task = author.Task(`render-${range}`, "misc");
        task.addCommand(renderBatch(settings, ["--tasks", range, "--finalize", "no"]));
        job.addTask(task);
        renders.push(task);
    }
    const manifest = author.Task("manifest", "misc");
    manifest.addCommand(renderBatch(settings, ["--finalize", "only"]));
    for (const task of renders) {
        manifest.addDependency(task);
    }
    job.addTask(manifest);
}
