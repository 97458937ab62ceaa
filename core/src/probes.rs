//! Probes: the scalar time series of `probes.csv`.

use crate::math::{Dim, Vector, barycentric, gather};
use crate::mesh::{Mesh, NO_ELEMENT};
use crate::particles::{Attr, AttrKind, Flags};
use crate::scene::spec::{ProbeKind, ProbeSpec};
use crate::simulation::Simulation;
use crate::world::World;

/// A probe resolved against the scene (material ids, attribute kinds).
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// Column name.
    pub name: String,
    /// What it measures.
    pub kind: ProbeKind,
    /// Attribute name and kind.
    pub attribute: Option<(String, AttrKind)>,
    /// Vector component (None: magnitude).
    pub component: Option<usize>,
    /// Point.
    pub at: Vec<f64>,
    /// Axis index.
    pub axis: usize,
    /// Material id filter.
    pub material: Option<u16>,
    /// A figure probe's field (index into the simulation's fields) and key.
    pub figure: Option<(usize, String)>,
}

impl Probe {
    /// Resolves a scene probe against a started simulation: the attribute must be registered,
    /// the figure reported by a field. Errors name the reason.
    pub fn resolve<D: Dim>(spec: &ProbeSpec, sim: &Simulation<D>) -> Result<Self, String> {
        let world = &sim.world;
        let material = match &spec.material {
            None => None,
            Some(m) => {
                Some(world.material_names.iter().position(|n| n == m).ok_or_else(|| format!("no material `{m}`"))?
                    as u16)
            }
        };
        let attribute = match &spec.attribute {
            None => None,
            Some(a) => {
                let attrs = world.particles.attributes();
                let found = attrs.iter().find(|x| x.name == a.as_str()).ok_or_else(|| {
                    let names: Vec<String> = attrs.iter().map(|x| x.name.to_string()).collect();
                    format!(
                        "no field declares an attribute `{a}` (registered: {})",
                        if names.is_empty() { "none".into() } else { names.join(", ") }
                    )
                })?;
                if let Some(c) = spec.component {
                    if found.kind != AttrKind::Vector || c >= D::N {
                        return Err(format!("component {c} of `{a}`, which is a {} attribute", found.kind));
                    }
                }
                Some((a.clone(), found.kind))
            }
        };
        let figure = match &spec.figure {
            None => None,
            Some(f) => Some(resolve_figure(f, sim)?),
        };
        Ok(Self {
            figure,
            name: spec.name.clone(),
            kind: spec.kind,
            attribute,
            component: spec.component,
            at: spec.at.clone().unwrap_or_default(),
            axis: spec.axis.map_or(0, |a| a.index()),
            material,
        })
    }

    fn selected(&self, world_flags: Flags, material: u16) -> bool {
        self.material.is_none_or(|m| m == material) && !world_flags.contains(Flags::WALL)
    }

    /// The probe's value now (NaN when undefined, e.g. no particle selected).
    pub fn value<D: Dim>(&self, sim: &Simulation<D>) -> f64 {
        let world = &sim.world;
        let p = &world.particles;
        let pts = p.positions();
        let scalar_at = |name: &str, kind: AttrKind| -> Vec<f64> {
            match kind {
                AttrKind::Vector => {
                    let v = p.get(&Attr::<D::Point>::named(name)).map(|s| s.to_vec()).unwrap_or_default();
                    v.iter()
                        .map(|x| match self.component {
                            Some(c) => x[c],
                            None => x.length(),
                        })
                        .collect()
                }
                AttrKind::Scalar => p.get(&Attr::<f64>::named(name)).map(|s| s.to_vec()).unwrap_or_default(),
                AttrKind::Index => {
                    p.get(&Attr::<u32>::named(name)).map(|s| s.iter().map(|&x| x as f64).collect()).unwrap_or_default()
                }
            }
        };
        match self.kind {
            ProbeKind::Count => (0..p.len()).filter(|&i| self.selected(p.flags()[i], p.materials()[i])).count() as f64,
            ProbeKind::Volume => world.mesh.total_measure(pts),
            ProbeKind::Mass => {
                let mut m = 0.0;
                for (e, s) in world.mesh.elements.iter().enumerate() {
                    let rho = element_density(world, s.as_ref());
                    m += rho * world.mesh.measure(pts, e);
                }
                m
            }
            ProbeKind::KineticEnergy => {
                let Ok(v) = p.get(&Attr::<D::Point>::new("velocity")) else { return 0.0 };
                let mass = lumped_mass(world);
                (0..p.len())
                    .filter(|&i| self.selected(p.flags()[i], p.materials()[i]))
                    .map(|i| 0.5 * mass[i] * v[i].norm_sq())
                    .sum()
            }
            ProbeKind::Front => front::<D>(world, self.axis, self.material),
            ProbeKind::Figure => {
                let (field, key) = self.figure.as_ref().expect("resolved");
                sim.fields[*field].figures().get(key).copied().unwrap_or(f64::NAN)
            }
            ProbeKind::Max | ProbeKind::Min | ProbeKind::Mean => {
                let (name, kind) = self.attribute.as_ref().expect("resolved");
                let vals = scalar_at(name, *kind);
                let sel: Vec<f64> =
                    (0..p.len()).filter(|&i| self.selected(p.flags()[i], p.materials()[i])).map(|i| vals[i]).collect();
                if sel.is_empty() {
                    return f64::NAN;
                }
                match self.kind {
                    ProbeKind::Max => sel.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    ProbeKind::Min => sel.iter().copied().fold(f64::INFINITY, f64::min),
                    _ => sel.iter().sum::<f64>() / sel.len() as f64,
                }
            }
            ProbeKind::Point => {
                let (name, kind) = self.attribute.as_ref().expect("resolved");
                let vals = scalar_at(name, *kind);
                let q = D::point(&self.at);
                match locate::<D>(&world.mesh, pts, &q) {
                    Some((e, w)) => {
                        world.mesh.elements[e].as_ref().iter().zip(&w).map(|(&v, wi)| vals[v as usize] * wi).sum()
                    }
                    None => {
                        // Outside the mesh: the nearest particle.
                        let i =
                            (0..pts.len()).min_by(|&a, &b| (pts[a] - q).norm_sq().total_cmp(&(pts[b] - q).norm_sq()));
                        i.map_or(f64::NAN, |i| vals[i])
                    }
                }
            }
        }
    }
}

/// A figure probe's `<field>.<key>`: the field's index and the key, or why not (with the
/// figures the scene's fields report).
fn resolve_figure<D: Dim>(name: &str, sim: &Simulation<D>) -> Result<(usize, String), String> {
    for (i, f) in sim.fields.iter().enumerate() {
        if let Some(key) = name.strip_prefix(f.name()).and_then(|k| k.strip_prefix('.')) {
            if f.figure_keys().iter().any(|k| k == key) {
                return Ok((i, key.to_string()));
            }
        }
    }
    let known = figure_names(sim);
    Err(format!(
        "no field reports a figure `{name}` (reported: {})",
        if known.is_empty() { "none".into() } else { known.join(", ") }
    ))
}

/// Every figure the simulation's fields report, as `<field>.<key>`.
pub fn figure_names<D: Dim>(sim: &Simulation<D>) -> Vec<String> {
    sim.fields.iter().flat_map(|f| f.figure_keys().into_iter().map(move |k| format!("{}.{k}", f.name()))).collect()
}

/// Density of an element: its non-wall nodes' material (the first one found).
fn element_density<D: Dim>(world: &World<D>, ids: &[u32]) -> f64 {
    let p = &world.particles;
    let node =
        ids.iter().map(|&v| v as usize).find(|&v| !p.flags()[v].contains(Flags::WALL)).unwrap_or(ids[0] as usize);
    world.materials.get(p.materials()[node] as usize).and_then(|m| m.density).unwrap_or(0.0)
}

/// Lumped nodal masses: each element gives `rho V / (D + 1)` to its nodes.
pub fn lumped_mass<D: Dim>(world: &World<D>) -> Vec<f64> {
    let pts = world.particles.positions();
    let mut m = vec![0.0; pts.len()];
    for (e, s) in world.mesh.elements.iter().enumerate() {
        let share = element_density(world, s.as_ref()) * world.mesh.measure(pts, e) / D::V as f64;
        for &v in s.as_ref() {
            m[v as usize] += share;
        }
    }
    m
}

/// The element containing `q` and its barycentric weights (brute force over elements).
pub fn locate<D: Dim>(mesh: &Mesh<D>, pts: &[D::Point], q: &D::Point) -> Option<(usize, Vec<f64>)> {
    let mut r: [&D::Point; 4] = [&pts[0]; 4];
    for (e, s) in mesh.elements.iter().enumerate() {
        gather::<D>(pts, s.as_ref(), &mut r);
        let w = barycentric::<D>(&r[..D::V], q);
        if w[..D::V].iter().all(|&x| x >= -1e-12) {
            return Some((e, w[..D::V].to_vec()));
        }
    }
    None
}

/// Largest coordinate along `axis` of the non-wall particles in the largest connected part of
/// the mesh (by measure): isolated particles and detached drops are left out.
pub fn front<D: Dim>(world: &World<D>, axis: usize, material: Option<u16>) -> f64 {
    let mesh = &world.mesh;
    let pts = world.particles.positions();
    let n = mesh.elements.len();
    if n == 0 {
        return f64::NAN;
    }
    let mut comp = vec![u32::MAX; n];
    let mut sizes: Vec<f64> = Vec::new();
    for start in 0..n {
        if comp[start] != u32::MAX {
            continue;
        }
        let c = sizes.len() as u32;
        let mut size = 0.0;
        let mut stack = vec![start];
        comp[start] = c;
        while let Some(e) = stack.pop() {
            size += mesh.measure(pts, e);
            for &nb in mesh.neighbors[e].as_ref() {
                if nb != NO_ELEMENT && comp[nb as usize] == u32::MAX {
                    comp[nb as usize] = c;
                    stack.push(nb as usize);
                }
            }
        }
        sizes.push(size);
    }
    let bulk = sizes.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map(|(i, _)| i as u32).unwrap_or(0);
    let p = &world.particles;
    let mut best = f64::NEG_INFINITY;
    for (e, s) in mesh.elements.iter().enumerate() {
        if comp[e] != bulk {
            continue;
        }
        for &v in s.as_ref() {
            let v = v as usize;
            if !p.flags()[v].contains(Flags::WALL) && material.is_none_or(|m| p.materials()[v] == m) {
                best = best.max(pts[v][axis]);
            }
        }
    }
    best
}
