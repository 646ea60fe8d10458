"""USD export of faces with usd-core (``pxr``): a UsdGeomMesh with time-sampled points, normals
and extents, UVs as ``primvars:st``, a UsdPreviewSurface material with the albedo texture (path
relative to the layer), stage metadata (``upAxis``, ``metersPerUnit``, time codes), and optionally
the linear bake as UsdSkel blend shapes with animated weights.

Positions are in the model's canonical space (+Y up, looking toward +Z) and unit; the stage says
so (``upAxis = Y``, ``metersPerUnit``) rather than converting points. Written to a temporary file
and renamed into place.
"""

import os
from pathlib import Path
from typing import Any

import numpy as np

from ._types import ArrayLike, Float32Array, PathLike
from .errors import SdfmNotInstalledError, SdfmValueError

METERS_PER_UNIT = {"mm": 0.001, "cm": 0.01, "m": 1.0}


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt  # noqa: F401
    except ImportError as e:
        raise SdfmNotInstalledError("USD export needs usd-core: python -m pip install usd-core") from e
    import pxr

    return pxr


def vertex_normals(vertices: ArrayLike, triangles: ArrayLike) -> Float32Array:
    """Area-weighted unit vertex normals, (V, 3) float32 (numpy, no Python loops)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    face = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, t[:, k], face)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.maximum(length, 1e-20)).astype(np.float32)


def _check(frames, triangles, uvs, triangle_uvs):
    frames = np.ascontiguousarray(frames, dtype=np.float32)
    if frames.ndim == 2:
        frames = frames[None]
    if frames.ndim != 3 or frames.shape[2] != 3 or frames.shape[0] < 1:
        raise SdfmValueError(f"invalid frames = shape {frames.shape}: expected (T, V, 3)")
    if not np.isfinite(frames).all():
        raise SdfmValueError("invalid frames: values must be finite")
    triangles = np.ascontiguousarray(triangles, dtype=np.int32)
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.min() < 0 or triangles.max() >= frames.shape[1]:
        raise SdfmValueError(f"invalid triangles = shape {triangles.shape}: expected (F, 3) indices below {frames.shape[1]}")
    if uvs is not None:
        uvs = np.ascontiguousarray(uvs, dtype=np.float32)
        triangle_uvs = np.ascontiguousarray(triangle_uvs, dtype=np.int32)
        if triangle_uvs.shape != triangles.shape or triangle_uvs.max() >= len(uvs):
            raise SdfmValueError(f"invalid triangle_uvs = shape {triangle_uvs.shape}: expected {triangles.shape} indices below {len(uvs)}")
    return frames, triangles, uvs, triangle_uvs


def write_face(path: PathLike, frames: ArrayLike, triangles: ArrayLike, *, uvs: ArrayLike | None = None,
               triangle_uvs: ArrayLike | None = None, unit: str = "mm", fps: float = 24.0, start_frame: int = 1,
               texture: PathLike | None = None, name: str = "Face", blendshapes: dict[str, Any] | None = None,
               metadata: dict[str, Any] | None = None) -> Path:
    """Writes a face animation to ``path`` (.usda or .usdc).

    frames: (T, V, 3) or (V, 3) positions; triangles: (F, 3); uvs (U, 2) + triangle_uvs (F, 3);
    texture: path of the albedo image (stored relative to the layer); blendshapes: optional dict
    with ``names`` (E), ``neutral`` (V, 3), ``deltas`` (E, V, 3) and ``weights`` (T, E) — the
    linear bake as a UsdSkel rig under ``/<name>Rig``; metadata: dict stored in the layer's
    customLayerData (seed, blendweights, model, …).
    """
    pxr = _pxr()
    Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt = pxr.Gf, pxr.Sdf, pxr.Usd, pxr.UsdGeom, pxr.UsdShade, pxr.UsdSkel, pxr.Vt
    frames, triangles, uvs, triangle_uvs = _check(frames, triangles, uvs, triangle_uvs)
    if unit not in METERS_PER_UNIT:
        raise SdfmValueError(f"invalid unit = {unit!r}: expected one of {sorted(METERS_PER_UNIT)}")
    path = Path(path)
    if path.suffix not in (".usda", ".usdc", ".usd"):
        raise SdfmValueError(f"invalid path = {str(path)!r}: expected a .usda, .usdc or .usd file")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, METERS_PER_UNIT[unit])
    end_frame = start_frame + len(frames) - 1
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start_frame)
    stage.SetEndTimeCode(end_frame)
    if metadata:
        stage.GetRootLayer().customLayerData = {"sdfm": _vt_dict(metadata, Vt)}

    root = UsdGeom.Xform.Define(stage, f"/{name}")
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("component")
    mesh = UsdGeom.Mesh.Define(stage, f"/{name}/Geometry")
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.ravel()))
    points, normals, extent = mesh.CreatePointsAttr(), mesh.CreateNormalsAttr(), mesh.CreateExtentAttr()
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    for k, verts in enumerate(frames):
        t = Usd.TimeCode(start_frame + k)
        points.Set(Vt.Vec3fArray.FromNumpy(verts), t)
        normals.Set(Vt.Vec3fArray.FromNumpy(vertex_normals(verts, triangles)), t)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, verts.min(0))), Gf.Vec3f(*map(float, verts.max(0)))]), t)
    if uvs is not None:
        st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
        st.Set(Vt.Vec2fArray.FromNumpy(uvs))
        st.SetIndices(Vt.IntArray.FromNumpy(triangle_uvs.ravel()))
    _bind_material(stage, name, mesh, texture, path.parent, pxr)
    if blendshapes is not None:
        _write_skel_rig(stage, name, frames, triangles, blendshapes, start_frame, pxr)
    stage.GetRootLayer().Export(str(tmp))
    os.replace(tmp, path)
    return path


def _vt_dict(d, Vt):
    """A JSON-like dict as USD dictionary values (numeric lists become VtDoubleArray)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[str(k)] = _vt_dict(v, Vt)
        elif isinstance(v, (list, tuple, np.ndarray)):
            out[str(k)] = Vt.DoubleArray.FromNumpy(np.asarray(v, dtype=np.float64).ravel())
        elif isinstance(v, (bool, int, float, str)):
            out[str(k)] = v
        else:
            out[str(k)] = str(v)
    return out


def _bind_material(stage, name, mesh, texture, layer_dir, pxr):
    Sdf, UsdShade = pxr.Sdf, pxr.UsdShade
    material = UsdShade.Material.Define(stage, f"/{name}/Materials/Skin")
    surface = UsdShade.Shader.Define(stage, f"/{name}/Materials/Skin/Surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.55)
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    if texture is not None:
        reader = UsdShade.Shader.Define(stage, f"/{name}/Materials/Skin/StReader")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        image = UsdShade.Shader.Define(stage, f"/{name}/Materials/Skin/Albedo")
        image.CreateIdAttr("UsdUVTexture")
        rel = os.path.relpath(Path(texture).resolve(), Path(layer_dir).resolve())
        image.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./" + rel.replace(os.sep, "/")))
        # PNG albedo is sRGB; EXR is linear (CONVENTIONS.md).
        color_space = "raw" if str(texture).lower().endswith(".exr") else "sRGB"
        image.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set(color_space)
        image.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
        image.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(image.ConnectableAPI(), "rgb")
    else:
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((0.8, 0.65, 0.55))
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)


def _write_skel_rig(stage, name, frames, triangles, blendshapes, start_frame, pxr):
    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = pxr.Gf, pxr.Sdf, pxr.Usd, pxr.UsdGeom, pxr.UsdSkel, pxr.Vt
    names = [str(n) for n in blendshapes["names"]]
    neutral = np.ascontiguousarray(blendshapes["neutral"], dtype=np.float32)
    deltas = np.ascontiguousarray(blendshapes["deltas"], dtype=np.float32)
    weights = np.ascontiguousarray(blendshapes["weights"], dtype=np.float32)
    if deltas.shape != (len(names),) + neutral.shape or weights.shape != (len(frames), len(names)):
        raise SdfmValueError(
            f"invalid blendshapes: deltas {deltas.shape} and weights {weights.shape} must be "
            f"({len(names)}, V, 3) and ({len(frames)}, {len(names)})")
    rig = UsdSkel.Root.Define(stage, f"/{name}Rig")
    skeleton = UsdSkel.Skeleton.Define(stage, f"/{name}Rig/Skeleton")
    skeleton.CreateJointsAttr([])
    anim = UsdSkel.Animation.Define(stage, f"/{name}Rig/Skeleton/Weights")
    anim.CreateBlendShapesAttr(names)
    attr = anim.CreateBlendShapeWeightsAttr()
    for k, w in enumerate(weights):
        attr.Set(Vt.FloatArray.FromNumpy(w), Usd.TimeCode(start_frame + k))
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, f"/{name}Rig/Geometry")
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.ravel()))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(neutral))
    lo = np.minimum(neutral.min(0), frames.min((0, 1)))
    hi = np.maximum(neutral.max(0), frames.max((0, 1)))
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    binding.CreateBlendShapesAttr(names)
    targets = []
    for i, n in enumerate(names):
        safe = "".join(c if c.isalnum() or c == "_" else "_" for c in n)
        shape = UsdSkel.BlendShape.Define(stage, f"/{name}Rig/Geometry/{safe}")
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(deltas[i]))
        targets.append(shape.GetPath())
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    rig.GetPrim()


def validate(path: PathLike) -> list[str]:
    """Errors reported by usd-core's validation framework for the stage at ``path`` (a list of
    strings; empty when the stage is clean)."""
    pxr = _pxr()
    from pxr import UsdValidation

    stage = pxr.Usd.Stage.Open(str(path))
    context = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in context.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error]
