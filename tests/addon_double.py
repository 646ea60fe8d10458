"""A small numpy face model with sdfm.model.FaceModel's interface (nonlinear in the blendweights,
identity-dependent expressions), used by the add-on tests only where the native sdfm.model is
not built. Saved as .npz so load errors (missing, corrupt) behave like files."""

import numpy as np

from sdfm.errors import SdfmFormatError, SdfmIOError, SdfmValueError


def grid(n):
    """An n×n vertex grid face (canonical: x right, y up, z toward the viewer) with UVs."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    verts = np.stack([(u - 0.5) * 150, (v - 0.5) * 200, 40 * np.cos((u - 0.5) * 2.5) * np.cos((v - 0.5) * 2)], -1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    uvs = np.stack([u.ravel(), v.ravel()], 1).astype(np.float32)
    return verts.reshape(-1, 3).astype(np.float32), tris, uvs


def save(path, expressions=("jaw_open", "smile", "brow_raise", "blink"), n=12, n_id=6, n_exp=5, seed=0):
    rng = np.random.default_rng(seed)
    ref, tris, uvs = grid(n)
    v, e = ref.shape[0], len(expressions)
    np.savez(path, reference=ref, triangles=tris, uvs=uvs,
             expressions=np.array(expressions), id_basis=rng.normal(0, 2, (n_id, v, 3)).astype(np.float32),
             exp_w=rng.normal(0, 1, (e, n_exp)).astype(np.float32),
             exp_basis=rng.normal(0, 3, (n_exp, v, 3)).astype(np.float32),
             cross=rng.normal(0, 0.3, (n_id, n_exp)).astype(np.float32),
             albedo=rng.uniform(0.2, 0.8, (v, 3)).astype(np.float32),
             alb_exp=rng.normal(0, 0.1, (e, v, 3)).astype(np.float32))
    return path


class Face:
    def __init__(self, model, z):
        self.m, self.z = model, np.asarray(z, np.float32)
        self.neutral_id = model.reference + np.einsum("i,ivc->vc", self.z, model.id_basis)

    def _code(self, b):
        b = np.atleast_2d(np.asarray(b, np.float32))
        if b.shape[1] != self.m.n_exp_in:
            raise SdfmValueError(f"invalid blendweights = shape {b.shape}: expected (frames, {self.m.n_exp_in})")
        return np.tanh(b @ self.m.exp_w) * (1 + self.z @ self.m.cross)

    def vertices(self, b):
        return (self.neutral_id[None] + np.einsum("fk,kvc->fvc", self._code(b), self.m.exp_basis)).astype(np.float32)

    def albedo(self, b):
        b = np.atleast_2d(np.asarray(b, np.float32))
        return np.clip(self.m.albedo[None] + np.einsum("fe,evc->fvc", np.tanh(b), self.m.alb_exp), 0, 1).astype(np.float32)


class FaceModel:
    @classmethod
    def load(cls, path, device="auto"):
        try:
            d = np.load(path, allow_pickle=False)
            m = cls()
            for k in d.files:
                setattr(m, k, d[k])
        except FileNotFoundError as exc:
            raise SdfmIOError(f"{path}: {exc}") from exc
        except Exception as exc:
            raise SdfmFormatError(f"{path}: not a face model ({exc})") from exc
        m.expressions = [str(x) for x in m.expressions]
        m.n_exp_in = len(m.expressions)
        m.triangle_uvs = m.triangles.copy()
        return m

    unit = "mm"
    has_albedo = True
    metadata = {}

    @property
    def vertex_count(self):
        return self.reference.shape[0]

    @property
    def n_id(self):
        return self.id_basis.shape[0]

    @property
    def n_exp(self):
        return self.exp_basis.shape[0]

    @property
    def mean_albedo(self):
        return self.albedo

    def sample_identity(self, seed):
        return np.random.default_rng(seed).normal(size=self.n_id).astype(np.float32)

    def mean_identity(self):
        return np.zeros(self.n_id, np.float32)

    def encode_identity(self, vertices, albedo=None):
        vertices = np.asarray(vertices, np.float32)
        if vertices.shape != self.reference.shape:
            raise SdfmValueError(f"invalid vertices = shape {vertices.shape}: expected ({self.vertex_count}, 3)")
        basis = self.id_basis.reshape(self.n_id, -1).T
        return np.linalg.lstsq(basis, (vertices - self.reference).ravel(), rcond=None)[0].astype(np.float32)

    def face(self, z):
        return Face(self, z)

    def decode(self, z, b):
        f = self.face(z)
        return f.vertices(b), f.albedo(b)
