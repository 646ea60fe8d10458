"""The whole-file checksum of sdfm's tensor files (issue 37): checked on every read, from Python
and the CLI; a tampered model or dataset raises the typed error naming the file and the field, a
file from before the checksum loads with a warning naming it as unverified, and this file's own
numpy/zlib sealing (tests/tensor_files.py) agrees byte for byte with the Rust writer."""

import json
import shutil
import struct
import warnings

import pytest

import sdfm.dataset
import sdfm.errors
import sdfm.model
import tensor_files
from conftest import run_sdfm


def _with_sdfm_metadata(data, key, value):
    """`data` with the `sdfm` metadata's `key` set to `value`, the checksum left as it was."""
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = json.loads(header["__metadata__"]["sdfm"])
    meta[key] = value
    header["__metadata__"]["sdfm"] = json.dumps(meta, separators=(",", ":"))
    return tensor_files.header_bytes(header) + data[8 + n:]


def _flipped_last_byte(data):
    return data[:-1] + bytes([data[-1] ^ 1])


@pytest.fixture
def model_copy(face_model_files, tmp_path):
    path = tmp_path / "model.sdfm"
    shutil.copyfile(face_model_files["main"], path)
    return path


@pytest.fixture(scope="module")
def synth_dataset(tmp_path_factory):
    """A small dataset written by the Rust writer (streamed: `sdfm synth`)."""
    out = tmp_path_factory.mktemp("synth")
    r = run_sdfm("synth", "--subjects", 3, "--vertices", 500, "--texture-size", 0, "--dynamic-subjects", 0, "--out", out)
    assert r.returncode == 0, r.stderr
    return out / "dataset.sdfmdata"


@pytest.fixture
def dataset_copy(synth_dataset, tmp_path):
    path = tmp_path / "data.sdfmdata"
    shutil.copyfile(synth_dataset, path)
    return path


def test_python_sealing_agrees_with_the_rust_writer(model_copy, dataset_copy):
    for path in (model_copy, dataset_copy):
        data = path.read_bytes()
        assert b'"file_crc32":"' in data[:4096] and b'"data_crc32"' not in data[:4096]
        assert tensor_files.seal(data) == data, path


def test_a_tampered_model_raises_the_typed_error_naming_file_and_field(model_copy):
    good = model_copy.read_bytes()
    for case in (_flipped_last_byte(good), _with_sdfm_metadata(good, "unit", "m")):
        model_copy.write_bytes(case)
        with pytest.raises(sdfm.errors.SdfmFormatError) as caught:
            sdfm.model.FaceModel.load(model_copy, device="cpu")
        message = str(caught.value)
        assert str(model_copy) in message and "'file_crc32'" in message and "corrupt" in message, message
    model_copy.write_bytes(good[:-8])
    with pytest.raises(sdfm.errors.SdfmFormatError, match="model.sdfm"):
        sdfm.model.FaceModel.load(model_copy, device="cpu")


def test_a_model_without_the_checksum_loads_with_a_warning_naming_it(model_copy):
    good = sdfm.model.FaceModel.load(model_copy, device="cpu")
    model_copy.write_bytes(tensor_files.without_checksum(model_copy.read_bytes()))
    with pytest.warns(sdfm.errors.SdfmWarning, match="unverified") as caught:
        legacy = sdfm.model.FaceModel.load(model_copy, device="cpu")
    assert any(str(model_copy) in str(w.message) for w in caught)
    assert legacy.expressions == good.expressions and legacy.vertex_count == good.vertex_count
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # `-W error`: the warning becomes the exception
        with pytest.raises(sdfm.errors.SdfmWarning):
            sdfm.model.FaceModel.load(model_copy, device="cpu")


def test_datasets_are_checked_by_info_and_say_what_was_found(dataset_copy):
    assert sdfm.dataset.info(dataset_copy).checksum.startswith("verified")
    good = dataset_copy.read_bytes()
    for case in (_flipped_last_byte(good), _with_sdfm_metadata(good, "unit", "m")):
        dataset_copy.write_bytes(case)
        with pytest.raises(sdfm.errors.SdfmFormatError, match="file_crc32"):
            sdfm.dataset.info(dataset_copy)
        r = run_sdfm("dataset", "info", dataset_copy)
        assert r.returncode == 1 and str(dataset_copy) in r.stderr and "corrupt" in r.stderr, r.stderr
    dataset_copy.write_bytes(tensor_files.without_checksum(good))
    with pytest.warns(sdfm.errors.SdfmWarning, match="unverified"):
        info = sdfm.dataset.info(dataset_copy)
    assert info.checksum.startswith("unverified")
    r = run_sdfm("dataset", "info", "--verify", dataset_copy)
    assert r.returncode == 0 and f"{dataset_copy}: unverified" in r.stderr, r.stderr
