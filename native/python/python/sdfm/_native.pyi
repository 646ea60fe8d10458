# Type stubs of the native module; tests/test_stubs.py checks them against it signature by signature.
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

def runtime_info() -> RuntimeInfo: ...
def set_threads(n: int) -> None: ...
def _debug_panic() -> None: ...
def read_bandwidth(*, megabytes: int = 256, runs: int = 3) -> float: ...
def affine_transform(points: npt.NDArray[np.float32], matrix: npt.NDArray[np.float32], *, device: str = "auto") -> npt.NDArray[np.float32]: ...

class FaceModel:
    @staticmethod
    def load(path: str, *, device: str = "auto") -> "FaceModel": ...
    expressions: list[str]
    vertex_count: int
    n_id: int
    n_exp: int
    unit: str
    has_albedo: bool
    half_precision_one_frame: bool
    reference: npt.NDArray[np.float32]
    mean_albedo: npt.NDArray[np.float32] | None
    triangles: npt.NDArray[np.int32]
    uvs: npt.NDArray[np.float32]
    triangle_uvs: npt.NDArray[np.int32]
    def metadata_json(self) -> str: ...
    def parts_json(self) -> str: ...
    def sample_identity(self, seed: int) -> npt.NDArray[np.float32]: ...
    def encode_identity(self, vertices: npt.NDArray[np.float32], *, albedo: npt.NDArray[np.float32] | None = None) -> npt.NDArray[np.float32]: ...
    def encode_expression(self, blendweights: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...
    def decode_blendweights(self, z_id: npt.NDArray[np.float32], blendweights: npt.NDArray[np.float32], *, out: tuple[npt.NDArray[np.float32], npt.NDArray[np.float32] | None] | None = None) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32] | None]: ...
    def decode_latent(self, z_id: npt.NDArray[np.float32], z_exp: npt.NDArray[np.float32]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32] | None]: ...
    def face(self, z_id: npt.NDArray[np.float32]) -> "FaceDecoder": ...

class FaceDecoder:
    z_id: npt.NDArray[np.float32]
    def vertices(self, blendweights: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...
    def offsets(self, blendweights: npt.NDArray[np.float32], rest: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...
    def albedo(self, blendweights: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...

def train_model(dataset_path: str, out_path: str, *, config_json: str | None = None, progress: object | None = None, checkpoint_dir: str | None = None, resume: str | None = None) -> TrainReport: ...
def compare_linear(model_path: str, dataset_path: str, *, device: str = "auto") -> LinearComparison: ...
def dataset_build(in_dir: str, out_file: str, *, manifest: str | None = None, preset: str = "generic", seed: int = 0, unit: str | None = None, stabilize: str = "rigid", bounded: bool = False, validation: int | None = None, test: int | None = None, paper_split: bool = False, store_textures: bool = True, follow_links: bool = False, progress: object | None = None) -> BuildReport: ...
def dataset_import_ict(model_dir: str, out_file: str, *, subjects: int, crop: str = "full", expressions: list[str] | None = None, seed: int = 0, validation: int | None = None, test: int | None = None, progress: object | None = None) -> BuildReport: ...
def apps_retarget(model_path: str, target_neutral: npt.NDArray[np.float32], weights: npt.NDArray[np.float32], *, device: str = "auto") -> npt.NDArray[np.float32]: ...
def apps_fit(model_path: str, meshes: list[npt.NDArray[np.float32]], *, neutral: npt.NDArray[np.float32] | None = None, actor_expressions: str | None = None, retarget: bool = False, optimize_latent: bool = False, refine_steps: int | None = None, latent_steps: int | None = None, prior_name: str | None = None, prior_weight: float | None = None, device: str = "auto") -> dict: ...
def apps_edit(weights: npt.NDArray[np.float32], expressions: list[str], expression: str, *, start: int, end: int, add: float | None = None, scale: float | None = None, ease: float = 8.0) -> npt.NDArray[np.float32]: ...
def apps_capture(model_path: str, landmarks: npt.NDArray[np.float32], z_id: list[float], *, landmark_model: str | None = None, fit_weights: bool = True, device: str = "auto", frames: list[int] | None = None) -> dict: ...
def apps_read_landmarks(path: str) -> dict: ...
def apps_mesh_sequence_files(path: str) -> tuple[list[str], list[int]]: ...
def apps_read_mesh_sequence(path: str) -> dict: ...
def apps_train_landmarks(dataset_path: str, model_path: str, *, out_path: str | None = None, config_json: str | None = None, progress: object | None = None, device: str = "auto") -> JobReport: ...
def apps_read_performance(path: str) -> dict: ...
def apps_read_arkit(path: str, expressions: list[str], *, fps: float, map_path: str | None = None, timecode_fps: float = 60.0) -> dict: ...
def apps_write_performance(path: str, weights: npt.NDArray[np.float32], expressions: list[str], *, frames: list[int] | None = None, fps: float = 24.0) -> None: ...
def apps_read_cache(path: str) -> dict: ...
def synth_generate(out_dir: str, *, subjects: int, vertices: int, texture_size: int, seed: int, dynamic_subjects: int, frames_per_subject: int, head: str | None = None, progress: object | None = None) -> SynthSummary: ...
def synth_template(vertices: int) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.int32], list[str]]: ...
def synth_evaluate(dataset_path: str, subject: int, blendweights: npt.NDArray[np.float32]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
def dataset_info(path: str) -> DatasetInfo: ...
def dataset_export(path: str, out_dir: str, *, progress: object | None = None) -> ExportReport: ...
def read_mesh(path: str) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.float32] | None]: ...
def rasterize_albedo(albedo: npt.NDArray[np.float32], uvs: npt.NDArray[np.float32], triangle_uvs: npt.NDArray[np.int32], triangles: npt.NDArray[np.int32], *, size: int, gutter: int = -1) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]: ...
def write_image(path: str, image: npt.NDArray[np.float32], *, exr_precision: str = "half") -> None: ...
def refuse_overwriting_inputs(inputs: list[tuple[str, str]], outputs: list[tuple[str, str]]) -> None: ...
def read_image(path: str) -> npt.NDArray[np.float32]: ...
def train_albedo(albedos: npt.NDArray[np.float32], textures: npt.NDArray[np.float32], uvs: npt.NDArray[np.float32], triangle_uvs: npt.NDArray[np.int32], triangles: npt.NDArray[np.int32], *, out: str, config_json: str = "{}", vgg: str | None = None, device: str = "auto") -> list[StepLosses]: ...

class SuperResolver:
    def __init__(self, path: str, *, device: str = "auto") -> None: ...
    def metadata_json(self) -> str: ...
    def upscale(self, low: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]: ...
    def texture(self, albedo: npt.NDArray[np.float32], uvs: npt.NDArray[np.float32], triangle_uvs: npt.NDArray[np.int32], triangles: npt.NDArray[np.int32]) -> npt.NDArray[np.float32]: ...

# Reports (native/python/src/reports.rs): frozen, one attribute per field of the core's report.

class Problem:
    what: str
    fix: str
    def to_dict(self) -> dict[str, Any]: ...

class RuntimeInfo:
    sdfm_version: str
    torch_version: str
    torch_version_loaded: str | None
    libtorch_loaded: str | None
    cuda_library: str | None
    cuda_reason: str
    cuda_available: bool
    cuda_devices: int
    auto_device: str
    threads: int
    problems: list[Problem]
    def to_dict(self) -> dict[str, Any]: ...

class EpochStats:
    epoch: int
    loss: float
    geometry_l1: float
    albedo_l1: float
    kl_id: float
    kl_exp: float
    validation_error: float | None
    def to_dict(self) -> dict[str, Any]: ...

class TrainReport:
    history: list[EpochStats]
    final_loss: float
    validation_error: float | None
    unit: str
    validation_subjects: list[int]
    seconds: float
    steps: int
    device: str
    protocol: str
    def to_dict(self) -> dict[str, Any]: ...

class LinearComparison:
    model_error: float
    linear_error: float
    unit: str
    frames: int
    held_out_subjects: list[int]
    train_subjects: int
    identity_components: int
    def to_dict(self) -> dict[str, Any]: ...

class Splits:
    train: list[int]
    validation: list[int]
    test: list[int]
    def to_dict(self) -> dict[str, Any]: ...

class ShapeResidual:
    subject: str
    shape: str
    rms: float
    def to_dict(self) -> dict[str, Any]: ...

class BuildReport:
    samples: int
    subjects: int
    expressions: int
    frames: int
    splits: Splits
    stabilization: list[ShapeResidual]
    frame_stabilization_max: float
    fit_residual_mean: float
    fit_residual_max: float
    def to_dict(self) -> dict[str, Any]: ...

class DatasetInfo:
    path: str
    size_bytes: int
    version: int
    unit: str
    vertices: int
    triangles: int
    uvs: int
    samples: int
    static_shapes: int
    dynamic_frames: int
    subjects: list[str]
    expressions: list[str]
    sequences: list[str]
    splits: Splits
    has_albedo: bool
    landmarks: int
    landmark_layout: str | None
    textures: int
    texture_size: int | None
    seed: int | None
    importer: str | None
    head: str | None
    max_linear_fit_residual: float
    mean_linear_fit_residual: float
    checksum: str
    def to_dict(self) -> dict[str, Any]: ...

class ExportReport:
    subjects: int
    meshes: int
    textures: int
    def to_dict(self) -> dict[str, Any]: ...

class SynthSummary:
    path: str
    subjects: int
    expressions: int
    static_samples: int
    dynamic_frames: int
    sequences: int
    vertices: int
    triangles: int
    textures: int
    texture_size: int
    seconds: float
    bytes: int
    def to_dict(self) -> dict[str, Any]: ...

class JobReport:
    files: list[str]
    warnings: list[str]
    summary: list[str]
    def to_dict(self) -> dict[str, Any]: ...

class StepLosses:
    step: int
    critic: float
    gradient_penalty: float
    adversarial: float
    l1: float
    vgg: float
    def to_dict(self) -> dict[str, Any]: ...
