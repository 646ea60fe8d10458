//! The procedural head topology: a grid over the face from the neck to the top of the forehead
//! and from ear to ear, cut open along the mouth line and the two eye lines (each cut has an
//! upper and a lower row of vertices so lips part and lids close), with a UV layout equal to the
//! grid's parameter domain.

use crate::{Error, Result};

/// Parameter-space position of the features, fixed for every resolution; cuts snap to grid rows.
pub const MOUTH_T: f32 = 0.30;
pub const MOUTH_HALF_S: f32 = 0.17;
pub const EYE_T: f32 = 0.58;
pub const EYE_INNER_S: f32 = 0.085;
pub const EYE_OUTER_S: f32 = 0.30;

/// Which side of a cut a vertex belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// Not on a cut (or a cut's corner, shared by both sides).
    None,
    /// Upper lip / upper lid row.
    Upper,
    /// Lower lip / lower lid row.
    Lower,
}

/// Which opening a cut is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Opening {
    Mouth,
    /// The subject's right eye (−x).
    RightEye,
    /// The subject's left eye (+x).
    LeftEye,
}

/// One cut: the row it lies on and, per interior column, its upper and lower vertex.
#[derive(Clone, Debug)]
pub struct Cut {
    pub opening: Opening,
    pub row: usize,
    /// Corner columns (shared vertices); interior columns are `first_column + 1 .. last_column`.
    pub first_column: usize,
    pub last_column: usize,
    /// Vertex indices of the cut's interior columns, upper side.
    pub upper: Vec<u32>,
    /// Same columns, lower side.
    pub lower: Vec<u32>,
    /// Parameters of the corners and row: s of the first/last column, t of the row.
    pub s0: f32,
    pub s1: f32,
    pub t: f32,
}

impl Cut {
    /// Vertex of column `c` on `side` (corners are shared).
    pub fn vertex(&self, template: &Template, c: usize, side: Side) -> u32 {
        if c > self.first_column && c < self.last_column {
            let k = c - self.first_column - 1;
            if side == Side::Lower {
                self.lower[k]
            } else {
                self.upper[k]
            }
        } else {
            template.grid_vertex(c, self.row)
        }
    }
}

/// The template mesh topology and its parameterisation.
#[derive(Clone, Debug)]
pub struct Template {
    pub columns: usize,
    pub rows: usize,
    /// Per vertex: s ∈ [−1, 1] ear to ear (−1 the subject's right), t ∈ [0, 1] neck to forehead top.
    pub params: Vec<[f32; 2]>,
    /// Per vertex: the side of a cut it lies on.
    pub side: Vec<Side>,
    /// Per vertex: grid column and row.
    pub cell: Vec<[u32; 2]>,
    pub triangles: Vec<[u32; 3]>,
    /// Per vertex UV = ((s + 1) / 2, t); (0, 0) bottom-left.
    pub uvs: Vec<[f32; 2]>,
    pub mouth: Cut,
    /// Subject's right eye, then left eye.
    pub eyes: [Cut; 2],
}

impl Template {
    /// A template with about `vertices` vertices (at least 500).
    pub fn new(vertices: usize) -> Result<Self> {
        if !(500..=2_000_000).contains(&vertices) {
            return Err(Error::invalid("vertices", vertices, "expected between 500 and 2,000,000"));
        }
        // Ear to ear is a bit longer than neck to forehead; an odd column count puts s = 0 on a column.
        let mut columns = ((vertices as f64 * 1.25).sqrt().round() as usize).max(21);
        if columns % 2 == 0 {
            columns += 1;
        }
        let rows = (vertices / columns).max(16);
        let s_of = |c: usize| -1.0 + 2.0 * c as f32 / (columns - 1) as f32;
        let t_of = |r: usize| r as f32 / (rows - 1) as f32;
        let column_at = |s: f32| (((s + 1.0) * 0.5 * (columns - 1) as f32).round() as usize).min(columns - 1);
        let row_at = |t: f32| ((t * (rows - 1) as f32).round() as usize).min(rows - 1);

        let mut params = Vec::with_capacity(columns * rows + columns);
        let mut side = Vec::with_capacity(params.capacity());
        let mut cell = Vec::with_capacity(params.capacity());
        for r in 0..rows {
            for c in 0..columns {
                params.push([s_of(c), t_of(r)]);
                side.push(Side::None);
                cell.push([c as u32, r as u32]);
            }
        }
        let center = columns / 2;
        let mouth_half = ((MOUTH_HALF_S * 0.5 * (columns - 1) as f32).round() as usize).max(2);
        let specs = [
            (Opening::Mouth, row_at(MOUTH_T), center - mouth_half, center + mouth_half),
            (Opening::RightEye, row_at(EYE_T), column_at(-EYE_OUTER_S), column_at(-EYE_INNER_S)),
            (Opening::LeftEye, row_at(EYE_T), column_at(EYE_INNER_S), column_at(EYE_OUTER_S)),
        ];
        let mut cuts = Vec::new();
        for (opening, row, first, last) in specs {
            if last < first + 2 {
                return Err(Error::invalid("vertices", vertices, "too few vertices to open the eyes and mouth"));
            }
            let mut upper = Vec::new();
            let mut lower = Vec::new();
            for c in first + 1..last {
                let v = (row * columns + c) as u32;
                side[v as usize] = Side::Upper;
                upper.push(v);
                lower.push(params.len() as u32);
                params.push([s_of(c), t_of(row)]);
                side.push(Side::Lower);
                cell.push([c as u32, row as u32]);
            }
            cuts.push(Cut { opening, row, first_column: first, last_column: last, upper, lower, s0: s_of(first), s1: s_of(last), t: t_of(row) });
        }
        let eyes = [cuts[1].clone(), cuts[2].clone()];
        let mouth = cuts[0].clone();

        // The vertex a triangle in the quad row `quad_row` (between rows quad_row and quad_row+1)
        // uses at grid (c, r): the lower duplicate when the quad lies below a cut row.
        let index = |c: usize, r: usize, quad_row: usize| -> u32 {
            for cut in &cuts {
                if r == cut.row && quad_row + 1 == cut.row && c > cut.first_column && c < cut.last_column {
                    return cut.lower[c - cut.first_column - 1];
                }
            }
            (r * columns + c) as u32
        };
        let mut triangles = Vec::with_capacity(2 * (columns - 1) * (rows - 1));
        for r in 0..rows - 1 {
            for c in 0..columns - 1 {
                let a = index(c, r, r);
                let b = index(c + 1, r, r);
                let d = index(c, r + 1, r);
                let e = index(c + 1, r + 1, r);
                // Counter-clockwise seen from the front (+z, s to the right, t up); diagonals
                // mirror about s = 0 so the topology is left-right symmetric.
                if c < center {
                    triangles.push([a, b, e]);
                    triangles.push([a, e, d]);
                } else {
                    triangles.push([a, b, d]);
                    triangles.push([b, e, d]);
                }
            }
        }
        let uvs = params.iter().map(|p| [(p[0] + 1.0) * 0.5, p[1]]).collect();
        Ok(Template { columns, rows, params, side, cell, triangles, uvs, mouth, eyes })
    }

    pub fn vertex_count(&self) -> usize {
        self.params.len()
    }

    /// The (upper-side) vertex at grid column `c`, row `r`.
    pub fn grid_vertex(&self, c: usize, r: usize) -> u32 {
        (r * self.columns + c) as u32
    }

    /// The cut a vertex lies on (including corners), if any.
    pub fn cut_of(&self, v: usize) -> Option<&Cut> {
        let [c, r] = self.cell[v];
        [&self.mouth, &self.eyes[0], &self.eyes[1]]
            .into_iter()
            .find(|cut| cut.row == r as usize && (cut.first_column..=cut.last_column).contains(&(c as usize)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::flipped_or_degenerate;

    /// The flat parameter-domain mesh (s, t, 0), opened slightly at the cuts.
    fn flat(t: &Template) -> Vec<[f32; 3]> {
        t.params.iter().zip(&t.side).map(|(p, s)| [p[0], p[1] + if *s == Side::Lower { -1e-3 } else { 0.0 }, 0.0]).collect()
    }

    #[test]
    fn resolution_follows_the_parameter() {
        for v in [2_000, 10_000, 49_000] {
            let t = Template::new(v).unwrap();
            let n = t.vertex_count() as f32;
            assert!((n / v as f32 - 1.0).abs() < 0.06, "asked {v}, got {n}");
            assert!(t.triangles.iter().flatten().all(|&i| (i as usize) < t.vertex_count()));
        }
        assert!(Template::new(100).is_err());
    }

    #[test]
    fn triangles_are_consistently_oriented_and_not_degenerate() {
        let t = Template::new(2_000).unwrap();
        let p = flat(&t);
        for tri in &t.triangles {
            let n = crate::mesh::triangle_normal(&p, *tri);
            assert!(n.z > 1e-6, "triangle {tri:?} is not counter-clockwise in the parameter domain");
        }
        assert_eq!(flipped_or_degenerate(&p, &p, &t.triangles, 0.5), 0);
    }

    #[test]
    fn cuts_separate_upper_and_lower_rows() {
        let t = Template::new(2_000).unwrap();
        for cut in [&t.mouth, &t.eyes[0], &t.eyes[1]] {
            assert_eq!(cut.upper.len(), cut.lower.len());
            assert!(cut.upper.len() >= 2);
            // No triangle uses both an upper-side and a lower-side vertex of the same cut: the lips part.
            for tri in &t.triangles {
                let up = tri.iter().any(|v| cut.upper.contains(v));
                let lo = tri.iter().any(|v| cut.lower.contains(v));
                assert!(!(up && lo), "triangle {tri:?} bridges the {:?} cut", cut.opening);
            }
            // Every edge of the cut is a boundary edge (used by exactly one triangle).
            let mut edges = std::collections::HashMap::new();
            for tri in &t.triangles {
                for k in 0..3 {
                    let (a, b) = (tri[k].min(tri[(k + 1) % 3]), tri[k].max(tri[(k + 1) % 3]));
                    *edges.entry((a, b)).or_insert(0) += 1;
                }
            }
            let e = (cut.upper[0].min(cut.upper[1]), cut.upper[0].max(cut.upper[1]));
            assert_eq!(edges[&e], 1);
        }
        assert!(t.eyes[0].s1 < 0.0 && t.eyes[1].s0 > 0.0);
        assert!((t.mouth.s0 + t.mouth.s1).abs() < 1e-5, "mouth is centred");
    }
}
