//! VTK XML unstructured grids (`.vtu`, ASCII) and the `.pvd` collection that lists them by time.
//!
//! Written by hand: the format is simple, and a writer specialised to our arrays is faster than a
//! general VTK library. Every particle is a point with all its attributes as point data (2D
//! vectors padded to three components, as ParaView expects); every element is a cell (triangle or
//! tetrahedron) and every isolated particle a vertex cell, with the material as cell data.

use crate::math::Dim;
use crate::particles::{AttrKind, Flags};
use crate::world::World;
use std::fmt::Write as _;

fn array(out: &mut String, ty: &str, name: &str, comps: usize, values: impl Iterator<Item = String>) {
    let _ = write!(
        out,
        "        <DataArray type=\"{ty}\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"ascii\">\n          "
    );
    for (k, v) in values.enumerate() {
        if k > 0 {
            out.push(' ');
        }
        out.push_str(&v);
    }
    out.push_str("\n        </DataArray>\n");
}

/// The VTU text of the world's current state.
pub fn vtu<D: Dim>(world: &World<D>) -> String {
    let p = &world.particles;
    let n = p.len();
    let isolated: Vec<usize> = (0..n).filter(|&i| p.flags()[i].contains(Flags::ISOLATED)).collect();
    let cells = world.mesh.len() + isolated.len();
    let mut s = String::with_capacity(200 * n);
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <UnstructuredGrid>\n");
    let _ = writeln!(s, "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{cells}\">");
    s.push_str("      <Points>\n");
    array(
        &mut s,
        "Float64",
        "position",
        3,
        p.positions().iter().map(|x| {
            let z = if D::N == 3 { x[2] } else { 0.0 };
            format!("{} {} {}", x[0], x[1], z)
        }),
    );
    s.push_str("      </Points>\n      <Cells>\n");
    let conn = world
        .mesh
        .elements
        .iter()
        .flat_map(|e| e.as_ref().to_vec())
        .map(|v| v.to_string())
        .chain(isolated.iter().map(|i| i.to_string()));
    array(&mut s, "Int64", "connectivity", 1, conn);
    let offsets = (1..=world.mesh.len())
        .map(|k| (k * D::V).to_string())
        .chain((1..=isolated.len()).map(|k| (world.mesh.len() * D::V + k).to_string()));
    array(&mut s, "Int64", "offsets", 1, offsets);
    let ty = if D::N == 2 { "5" } else { "10" };
    array(
        &mut s,
        "UInt8",
        "types",
        1,
        std::iter::repeat_n(ty.to_string(), world.mesh.len())
            .chain(std::iter::repeat_n("1".to_string(), isolated.len())),
    );
    s.push_str("      </Cells>\n      <PointData>\n");
    array(&mut s, "Int64", "id", 1, p.ids().iter().map(|x| x.to_string()));
    array(&mut s, "UInt8", "flags", 1, p.flags().iter().map(|f| f.bits().to_string()));
    array(&mut s, "Int32", "material", 1, p.materials().iter().map(|m| m.to_string()));
    for a in p.attributes() {
        let v = p.values_f64(&a.name).unwrap_or_default();
        match a.kind {
            AttrKind::Vector => array(
                &mut s,
                "Float64",
                &a.name,
                3,
                (0..n).map(|i| {
                    let z = if D::N == 3 { v[3 * i + 2] } else { 0.0 };
                    format!("{} {} {}", v[D::N * i], v[D::N * i + 1], z)
                }),
            ),
            AttrKind::Scalar => array(&mut s, "Float64", &a.name, 1, v.iter().map(|x| x.to_string())),
            AttrKind::Index => array(&mut s, "Int64", &a.name, 1, v.iter().map(|x| (*x as i64).to_string())),
        }
    }
    s.push_str("      </PointData>\n      <CellData>\n");
    let elem_mat = world.mesh.elements.iter().map(|e| {
        let ids = e.as_ref();
        let v =
            ids.iter().map(|&v| v as usize).find(|&v| !p.flags()[v].contains(Flags::WALL)).unwrap_or(ids[0] as usize);
        p.materials()[v].to_string()
    });
    array(&mut s, "Int32", "material", 1, elem_mat.chain(isolated.iter().map(|&i| p.materials()[i].to_string())));
    s.push_str("      </CellData>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// The PVD collection listing `(time, relative file)` frames.
pub fn pvd(frames: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, f) in frames {
        let _ = writeln!(s, "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>");
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    s
}
