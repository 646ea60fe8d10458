# Defaults the Deadline Cloud submitter shows (override with -p NAME=VALUE on submit).
parameterValues:
- name: Count
  value: 1000
- name: ChunkSize
  value: 50
- name: Resolution
  value: 512
- name: Engine
  value: CYCLES
