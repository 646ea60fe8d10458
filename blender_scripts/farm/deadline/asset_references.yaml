# Job attachments: what Deadline Cloud uploads beside the job (the model and the sdfm checkout
# come in through the Model and SdfmRoot PATH parameters, dataFlow IN) and downloads after it
# (OutputDir, dataFlow OUT). Nothing else is needed.
assetReferences:
  inputs:
    filenames: []
    directories: []
  outputs:
    directories: []
  referencedPaths: []
