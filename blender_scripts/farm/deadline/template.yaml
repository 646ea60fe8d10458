# Open Job Description job template of a synthetic-face dataset (docs/synthetic-data.md, "Farms").
# This folder is a Deadline Cloud job bundle (template.yaml, parameter_values.yaml,
# asset_references.yaml): `deadline bundle submit blender_scripts/farm/deadline -p Model=… …`.
# Locally, with no farm: `openjd run blender_scripts/farm/deadline/template.yaml --step Render -p …`.
# Render's tasks are chunks of image numbers (TASK_CHUNKING): Blender and the model load once per
# chunk; each chunk skips images already done, so a requeued chunk resumes. Manifest runs last.
specificationVersion: jobtemplate-2023-09
extensions: [TASK_CHUNKING]
name: "sdfm faces: {{Param.Count}} images at {{Param.Resolution}}px ({{Param.Engine}})"
parameterDefinitions:
- name: Model
  type: PATH
  objectType: FILE
  dataFlow: IN
  description: the sdfm model file (.sdfm)
- name: Count
  type: INT
  default: 100
  minValue: 1
  description: images in the dataset (the first Count of identities × expressions × views)
- name: ChunkSize
  type: INT
  default: 50
  minValue: 1
  description: images per task chunk (one Blender start each)
- name: Resolution
  type: INT
  default: 512
  minValue: 16
- name: Engine
  type: STRING
  default: CYCLES
  allowedValues: [CYCLES, WORKBENCH, EEVEE]
- name: Samples
  type: INT
  default: 16
  minValue: 1
- name: Vary
  type: STRING
  default: all
  description: what is drawn per image (pose, camera, light, all)
- name: VarietySeed
  type: INT
  default: 0
- name: Expressions
  type: STRING
  default: neutral,one-hot
- name: OutputDir
  type: PATH
  objectType: DIRECTORY
  dataFlow: OUT
  description: the dataset folder (images, sidecars, manifest.jsonl, contact_sheet.png)
- name: SdfmRoot
  type: PATH
  objectType: DIRECTORY
  dataFlow: IN
  description: an sdfm checkout (its blender_scripts/ and addon/)
- name: Python
  type: STRING
  default: python
  description: a Python with bpy and sdfm (the venv scripts/setup.sh builds)
steps:
- name: Render
  parameterSpace:
    taskParameterDefinitions:
    - name: Image
      type: CHUNK[INT]
      range: "1-{{Param.Count}}"
      chunks:
        defaultTaskCount: "{{Param.ChunkSize}}"
        rangeConstraint: CONTIGUOUS
  script:
    actions:
      onRun:
        command: "{{Param.Python}}"
        args: ["{{Param.SdfmRoot}}/blender_scripts/render_batch.py", "--model", "{{Param.Model}}",
               "--out", "{{Param.OutputDir}}", "--count", "{{Param.Count}}", "--expressions", "{{Param.Expressions}}",
               "--resolution", "{{Param.Resolution}}", "--engine", "{{Param.Engine}}", "--samples", "{{Param.Samples}}",
               "--vary", "{{Param.Vary}}", "--variety-seed", "{{Param.VarietySeed}}",
               "--tasks", "{{Task.Param.Image}}", "--finalize", "no"]
- name: Manifest
  dependencies:
  - dependsOn: Render
  script:
    actions:
      onRun:
        command: "{{Param.Python}}"
        args: ["{{Param.SdfmRoot}}/blender_scripts/render_batch.py", "--out", "{{Param.OutputDir}}",
               "--model", "{{Param.Model}}", "--finalize", "only"]
