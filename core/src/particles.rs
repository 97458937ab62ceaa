//! Particles: the nodes of the PFEM mesh, stored as columns (structure of arrays).
//!
//! Positions, stable ids, flags and material ids always exist; every other nodal quantity is a
//! typed attribute column that a field registers when it needs it, so a scene allocates only
//! what its fields declare. Removal keeps the order of the survivors and new particles are
//! appended with increasing ids, so ids stay sorted by index and lookup is a binary search.
//! Positions interleave their coordinates (one `D::Point` per particle) because every geometric
//! kernel reads all coordinates of a point together.

use crate::math::Dim;
use nalgebra::{Vector2, Vector3};
use std::any::Any;
use std::borrow::Cow;
use std::fmt;
use std::marker::PhantomData;

/// A particle's identity, stable across insertion and removal of other particles.
pub type ParticleId = u64;

/// The material id of particles whose body names no material (walls may omit it): no
/// material's properties or temperature apply to them.
pub const NO_MATERIAL: u16 = u16::MAX;

bitflags::bitflags! {
    /// What a particle is and where it sits.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
    pub struct Flags: u8 {
        /// Belongs to a fluid (moves with the flow).
        const FLUID = 1 << 0;
        /// Belongs to a wall: its motion is prescribed (fixed when at rest); never removed.
        const WALL = 1 << 1;
        /// On the boundary of the meshed domain after the last remesh (a wall or free-surface
        /// facet; not a mirror plane's, which the mirror image continues).
        const BOUNDARY = 1 << 2;
        /// A fluid particle on the boundary that is not on a wall: the free surface.
        const FREE_SURFACE = 1 << 3;
        /// In no element after the last remesh: it flies ballistically.
        const ISOLATED = 1 << 4;
        /// Shares an element with a particle of another material.
        const INTERFACE = 1 << 5;
        /// Belongs to a rigid or deformable solid body.
        const SOLID = 1 << 6;
        /// A fluid particle still inside an inlet: its velocity is prescribed.
        const INLET = 1 << 7;
    }
}

/// The kind of values an attribute column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum AttrKind {
    /// One f64 per particle.
    Scalar,
    /// One vector (2 or 3 components) per particle.
    Vector,
    /// One integer per particle (not interpolated: new particles take the nearest source's).
    Index,
}

impl fmt::Display for AttrKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AttrKind::Scalar => "scalar",
            AttrKind::Vector => "vector",
            AttrKind::Index => "index",
        })
    }
}

/// A value type that can live in an attribute column.
pub trait AttrValue: Copy + Default + Send + Sync + fmt::Debug + 'static {
    /// Its kind.
    const KIND: AttrKind;
    /// Value at a new particle from weighted sources (weights sum to one).
    fn interpolate(sources: &[(Self, f64)]) -> Self;
}

impl AttrValue for f64 {
    const KIND: AttrKind = AttrKind::Scalar;
    fn interpolate(s: &[(Self, f64)]) -> Self {
        s.iter().map(|(v, w)| v * w).sum()
    }
}

macro_rules! vector_attr {
    ($t:ty) => {
        impl AttrValue for $t {
            const KIND: AttrKind = AttrKind::Vector;
            fn interpolate(s: &[(Self, f64)]) -> Self {
                s.iter().fold(<$t>::zeros(), |a, (v, w)| a + v * *w)
            }
        }
    };
}
vector_attr!(Vector2<f64>);
vector_attr!(Vector3<f64>);

impl AttrValue for u32 {
    const KIND: AttrKind = AttrKind::Index;
    fn interpolate(s: &[(Self, f64)]) -> Self {
        s.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|x| x.0).unwrap_or_default()
    }
}

/// The untyped name and kind of an attribute, as fields declare what they read and write.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub struct AttrId {
    /// Column name, e.g. `"velocity"`.
    pub name: Cow<'static, str>,
    /// Value kind.
    pub kind: AttrKind,
}

impl fmt::Display for AttrId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name, self.kind)
    }
}

/// A typed key to an attribute column.
pub struct Attr<T> {
    name: Cow<'static, str>,
    _t: PhantomData<fn() -> T>,
}

impl<T> Clone for Attr<T> {
    fn clone(&self) -> Self {
        Self { name: self.name.clone(), _t: PhantomData }
    }
}

impl<T> fmt::Debug for Attr<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Attr({})", self.name)
    }
}

impl<T: AttrValue> Attr<T> {
    /// A key with a static name (usable in `const`).
    pub const fn new(name: &'static str) -> Self {
        Self { name: Cow::Borrowed(name), _t: PhantomData }
    }
    /// A key with a name built at run time.
    pub fn named(name: impl Into<String>) -> Self {
        Self { name: Cow::Owned(name.into()), _t: PhantomData }
    }
    /// Column name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Untyped identity.
    pub fn id(&self) -> AttrId {
        AttrId { name: self.name.clone(), kind: T::KIND }
    }
}

/// An attribute column with a value type known only at run time.
trait Column: Send + Sync {
    fn kind(&self) -> AttrKind;
    fn type_name(&self) -> &'static str;
    fn len(&self) -> usize;
    fn retain(&mut self, keep: &[bool]);
    fn push_default(&mut self);
    fn push_interpolated(&mut self, sources: &[(usize, f64)]);
    fn as_any(&self) -> &dyn Any;
    fn as_any_mut(&mut self) -> &mut dyn Any;
    fn clone_box(&self) -> Box<dyn Column>;
    fn values_f64(&self) -> Vec<f64>;
}

struct Typed<T: AttrValue>(Vec<T>);

impl<T: AttrValue> Column for Typed<T> {
    fn kind(&self) -> AttrKind {
        T::KIND
    }
    fn type_name(&self) -> &'static str {
        std::any::type_name::<T>()
    }
    fn len(&self) -> usize {
        self.0.len()
    }
    fn retain(&mut self, keep: &[bool]) {
        let mut k = 0;
        self.0.retain(|_| {
            k += 1;
            keep[k - 1]
        });
    }
    fn push_default(&mut self) {
        self.0.push(T::default());
    }
    fn push_interpolated(&mut self, sources: &[(usize, f64)]) {
        let s: Vec<(T, f64)> = sources.iter().map(|&(i, w)| (self.0[i], w)).collect();
        self.0.push(T::interpolate(&s));
    }
    fn as_any(&self) -> &dyn Any {
        &self.0
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        &mut self.0
    }
    fn clone_box(&self) -> Box<dyn Column> {
        Box::new(Typed(self.0.clone()))
    }
    fn values_f64(&self) -> Vec<f64> {
        let any = &self.0 as &dyn Any;
        if let Some(v) = any.downcast_ref::<Vec<f64>>() {
            return v.clone();
        }
        if let Some(v) = any.downcast_ref::<Vec<u32>>() {
            return v.iter().map(|&x| x as f64).collect();
        }
        if let Some(v) = any.downcast_ref::<Vec<Vector2<f64>>>() {
            return v.iter().flat_map(|p| [p.x, p.y]).collect();
        }
        if let Some(v) = any.downcast_ref::<Vec<Vector3<f64>>>() {
            return v.iter().flat_map(|p| [p.x, p.y, p.z]).collect();
        }
        Vec::new()
    }
}

/// Why an attribute could not be registered or found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AttrError {
    /// The name exists with another value type.
    #[error("attribute `{name}` is registered as {existing}, not {requested}")]
    TypeMismatch {
        /// Column name.
        name: String,
        /// Registered value type.
        existing: &'static str,
        /// Requested value type.
        requested: &'static str,
    },
    /// No such column.
    #[error("attribute `{0}` is not registered (no field declared it)")]
    Missing(String),
}

/// Saved copies of some attribute columns (and optionally positions), to restart a coupling
/// iteration from the start of the step.
pub struct Snapshot<D: Dim> {
    columns: Vec<(String, Box<dyn Column>)>,
    positions: Option<Vec<D::Point>>,
}

/// All particle data in a plain form, for checkpoints.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct ParticlesState<D: Dim> {
    pos: Vec<D::Point>,
    id: Vec<ParticleId>,
    flags: Vec<Flags>,
    material: Vec<u16>,
    next_id: ParticleId,
    columns: Vec<(String, ColumnState<D>)>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
enum ColumnState<D: Dim> {
    Scalar(Vec<f64>),
    Vector(Vec<D::Point>),
    Index(Vec<u32>),
}

/// Where the particles of one id list (`old`, ascending, as particle ids always are) sit in
/// another (`new`, ascending): per old index, the new one, or `u32::MAX` for a particle no
/// longer there. One merge of the two lists.
pub fn carry_over(old: &[ParticleId], new: &[ParticleId]) -> Vec<u32> {
    let mut now = vec![u32::MAX; old.len()];
    let mut j = 0;
    for (i, id) in old.iter().enumerate() {
        while j < new.len() && new[j] < *id {
            j += 1;
        }
        if j < new.len() && new[j] == *id {
            now[i] = j as u32;
        }
    }
    now
}

/// How indices changed when particles were removed: `new_index[old]` or `u32::MAX` if removed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Renumbering {
    /// New index of each old index, `u32::MAX` for a removed particle.
    pub new_index: Vec<u32>,
    /// Ids of the removed particles.
    pub removed: Vec<ParticleId>,
}

/// The particle store.
pub struct Particles<D: Dim> {
    pos: Vec<D::Point>,
    id: Vec<ParticleId>,
    flags: Vec<Flags>,
    material: Vec<u16>,
    /// Attribute columns sorted by name (binary search; disjoint mutable access by splitting).
    columns: Vec<(String, Box<dyn Column>)>,
    next_id: ParticleId,
}

impl<D: Dim> Clone for Particles<D> {
    fn clone(&self) -> Self {
        Self {
            pos: self.pos.clone(),
            id: self.id.clone(),
            flags: self.flags.clone(),
            material: self.material.clone(),
            columns: self.columns.iter().map(|(k, c)| (k.clone(), c.clone_box())).collect(),
            next_id: self.next_id,
        }
    }
}

impl<D: Dim> fmt::Debug for Particles<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Particles").field("len", &self.len()).field("attributes", &self.attributes()).finish()
    }
}

impl<D: Dim> Default for Particles<D> {
    fn default() -> Self {
        Self::new()
    }
}

impl<D: Dim> Particles<D> {
    /// An empty store.
    pub fn new() -> Self {
        Self {
            pos: Vec::new(),
            id: Vec::new(),
            flags: Vec::new(),
            material: Vec::new(),
            columns: Vec::new(),
            next_id: 0,
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Appends a particle; attribute values start at their defaults. Returns its index.
    pub fn add(&mut self, p: D::Point, flags: Flags, material: u16) -> usize {
        for (_, c) in self.columns.iter_mut() {
            c.push_default();
        }
        self.push_core(p, flags, material)
    }

    /// Appends a particle whose attributes are interpolated from `sources` (index, weight), for
    /// instance the shape functions of the element it was inserted in. Returns its index.
    pub fn add_interpolated(&mut self, p: D::Point, flags: Flags, material: u16, sources: &[(usize, f64)]) -> usize {
        for (_, c) in self.columns.iter_mut() {
            c.push_interpolated(sources);
        }
        self.push_core(p, flags, material)
    }

    fn push_core(&mut self, p: D::Point, flags: Flags, material: u16) -> usize {
        self.pos.push(p);
        self.id.push(self.next_id);
        self.next_id += 1;
        self.flags.push(flags);
        self.material.push(material);
        self.pos.len() - 1
    }

    /// Removes the particles whose `remove` entry is true, keeping the order of the others.
    pub fn remove(&mut self, remove: &[bool]) -> Renumbering {
        assert_eq!(remove.len(), self.len(), "one removal flag per particle");
        let keep: Vec<bool> = remove.iter().map(|r| !r).collect();
        let mut new_index = vec![u32::MAX; self.len()];
        let mut removed = Vec::new();
        let mut k = 0u32;
        for (i, &r) in remove.iter().enumerate() {
            if r {
                removed.push(self.id[i]);
            } else {
                new_index[i] = k;
                k += 1;
            }
        }
        retain(&mut self.pos, &keep);
        retain(&mut self.id, &keep);
        retain(&mut self.flags, &keep);
        retain(&mut self.material, &keep);
        for (_, c) in self.columns.iter_mut() {
            c.retain(&keep);
        }
        Renumbering { new_index, removed }
    }

    /// Positions.
    pub fn positions(&self) -> &[D::Point] {
        &self.pos
    }
    /// Positions, mutable.
    pub fn positions_mut(&mut self) -> &mut [D::Point] {
        &mut self.pos
    }
    /// Stable ids, ascending with the index.
    pub fn ids(&self) -> &[ParticleId] {
        &self.id
    }
    /// Index of a particle id.
    pub fn index_of(&self, id: ParticleId) -> Option<usize> {
        self.id.binary_search(&id).ok()
    }
    /// Flags.
    pub fn flags(&self) -> &[Flags] {
        &self.flags
    }
    /// Flags, mutable.
    pub fn flags_mut(&mut self) -> &mut [Flags] {
        &mut self.flags
    }
    /// Material ids.
    pub fn materials(&self) -> &[u16] {
        &self.material
    }
    /// Material ids, mutable.
    pub fn materials_mut(&mut self) -> &mut [u16] {
        &mut self.material
    }
    /// The id the next particle will get.
    pub fn next_id(&self) -> ParticleId {
        self.next_id
    }

    fn find(&self, name: &str) -> Result<usize, usize> {
        self.columns.binary_search_by(|(k, _)| k.as_str().cmp(name))
    }

    /// Registers an attribute column (idempotent for the same type). Values start at the
    /// type's default.
    pub fn register<T: AttrValue>(&mut self, attr: &Attr<T>) -> Result<(), AttrError> {
        match self.find(attr.name()) {
            Ok(k) => {
                let c = &self.columns[k].1;
                if c.as_any().downcast_ref::<Vec<T>>().is_none() {
                    return Err(AttrError::TypeMismatch {
                        name: attr.name().to_string(),
                        existing: c.type_name(),
                        requested: std::any::type_name::<T>(),
                    });
                }
                Ok(())
            }
            Err(k) => {
                self.columns.insert(k, (attr.name().to_string(), Box::new(Typed(vec![T::default(); self.len()]))));
                Ok(())
            }
        }
    }

    /// Whether a column exists.
    pub fn has(&self, name: &str) -> bool {
        self.find(name).is_ok()
    }

    /// A column's values.
    pub fn get<T: AttrValue>(&self, attr: &Attr<T>) -> Result<&[T], AttrError> {
        self.find(attr.name())
            .ok()
            .and_then(|k| self.columns[k].1.as_any().downcast_ref::<Vec<T>>())
            .map(|v| v.as_slice())
            .ok_or_else(|| AttrError::Missing(attr.name().to_string()))
    }

    /// A column's values, mutable.
    pub fn get_mut<T: AttrValue>(&mut self, attr: &Attr<T>) -> Result<&mut [T], AttrError> {
        let k = self.find(attr.name()).map_err(|_| AttrError::Missing(attr.name().to_string()))?;
        self.columns[k]
            .1
            .as_any_mut()
            .downcast_mut::<Vec<T>>()
            .map(|v| v.as_mut_slice())
            .ok_or_else(|| AttrError::Missing(attr.name().to_string()))
    }

    /// Two different columns at once, the first mutable.
    pub fn get_pair_mut<A: AttrValue, B: AttrValue>(
        &mut self,
        a: &Attr<A>,
        b: &Attr<B>,
    ) -> Result<(&mut [A], &[B]), AttrError> {
        let ka = self.find(a.name()).map_err(|_| AttrError::Missing(a.name().to_string()))?;
        let kb = self.find(b.name()).map_err(|_| AttrError::Missing(b.name().to_string()))?;
        assert_ne!(ka, kb, "get_pair_mut needs two different columns");
        let (ca, cb) = if ka < kb {
            let (lo, hi) = self.columns.split_at_mut(kb);
            (&mut lo[ka].1, &hi[0].1)
        } else {
            let (lo, hi) = self.columns.split_at_mut(ka);
            (&mut hi[0].1, &lo[kb].1)
        };
        let va = ca.as_any_mut().downcast_mut::<Vec<A>>().ok_or_else(|| AttrError::Missing(a.name().to_string()))?;
        let vb = cb.as_any().downcast_ref::<Vec<B>>().ok_or_else(|| AttrError::Missing(b.name().to_string()))?;
        Ok((va.as_mut_slice(), vb.as_slice()))
    }

    /// Everything, for a checkpoint.
    pub fn to_state(&self) -> ParticlesState<D> {
        let columns = self
            .columns
            .iter()
            .map(|(n, c)| {
                let any = c.as_any();
                let st = if let Some(v) = any.downcast_ref::<Vec<f64>>() {
                    ColumnState::Scalar(v.clone())
                } else if let Some(v) = any.downcast_ref::<Vec<D::Point>>() {
                    ColumnState::Vector(v.clone())
                } else if let Some(v) = any.downcast_ref::<Vec<u32>>() {
                    ColumnState::Index(v.clone())
                } else {
                    unreachable!("columns hold f64, D::Point or u32")
                };
                (n.clone(), st)
            })
            .collect();
        ParticlesState {
            pos: self.pos.clone(),
            id: self.id.clone(),
            flags: self.flags.clone(),
            material: self.material.clone(),
            next_id: self.next_id,
            columns,
        }
    }

    /// Rebuilds the store from [`to_state`](Self::to_state).
    pub fn from_state(s: ParticlesState<D>) -> Self {
        let columns = s
            .columns
            .into_iter()
            .map(|(n, c)| {
                let b: Box<dyn Column> = match c {
                    ColumnState::Scalar(v) => Box::new(Typed(v)),
                    ColumnState::Vector(v) => Box::new(Typed(v)),
                    ColumnState::Index(v) => Box::new(Typed(v)),
                };
                (n, b)
            })
            .collect();
        Self { pos: s.pos, id: s.id, flags: s.flags, material: s.material, columns, next_id: s.next_id }
    }

    /// Copies of the named columns (those that exist) and, if asked, the positions.
    pub fn snapshot(&self, names: &[String], positions: bool) -> Snapshot<D> {
        let columns = names
            .iter()
            .filter_map(|n| self.find(n).ok().map(|k| (n.clone(), self.columns[k].1.clone_box())))
            .collect();
        Snapshot { columns, positions: positions.then(|| self.pos.clone()) }
    }

    /// Puts back what [`snapshot`](Self::snapshot) saved (the particle set must not have
    /// changed in between).
    pub fn restore(&mut self, s: &Snapshot<D>) {
        for (n, c) in &s.columns {
            if let Ok(k) = self.find(n) {
                self.columns[k].1 = c.clone_box();
            }
        }
        if let Some(p) = &s.positions {
            self.pos.clone_from(p);
        }
    }

    /// Registered attributes, sorted by name.
    pub fn attributes(&self) -> Vec<AttrId> {
        self.columns.iter().map(|(k, c)| AttrId { name: Cow::Owned(k.clone()), kind: c.kind() }).collect()
    }

    /// A column's values flattened to f64 (vectors as consecutive components), for output.
    pub fn values_f64(&self, name: &str) -> Option<Vec<f64>> {
        self.find(name).ok().map(|k| self.columns[k].1.values_f64())
    }

    /// Checks that every column has one value per particle.
    pub fn check_consistency(&self) -> Result<(), String> {
        let n = self.len();
        if self.id.len() != n || self.flags.len() != n || self.material.len() != n {
            return Err("core columns differ in length".into());
        }
        for (k, c) in &self.columns {
            if c.len() != n {
                return Err(format!("column `{k}` has {} values for {n} particles", c.len()));
            }
        }
        Ok(())
    }
}

fn retain<T>(v: &mut Vec<T>, keep: &[bool]) {
    let mut k = 0;
    v.retain(|_| {
        k += 1;
        keep[k - 1]
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::D2;

    const TEMPERATURE: Attr<f64> = Attr::new("temperature");

    #[test]
    fn columns_follow_insertion_and_removal_and_ids_are_stable() {
        let mut p = Particles::<D2>::new();
        for i in 0..5 {
            p.add(D2::point(&[i as f64, 0.0]), Flags::FLUID, 0);
        }
        assert!(p.attributes().is_empty(), "nothing allocated before a field asks");
        p.register(&TEMPERATURE).unwrap();
        let vel = Attr::<Vector2<f64>>::new("velocity");
        p.register(&vel).unwrap();
        p.get_mut(&TEMPERATURE).unwrap().copy_from_slice(&[10.0, 20.0, 30.0, 40.0, 50.0]);
        let r = p.remove(&[false, true, false, true, false]);
        assert_eq!(r.new_index, vec![0, u32::MAX, 1, u32::MAX, 2]);
        assert_eq!(r.removed, vec![1, 3]);
        assert_eq!(p.get(&TEMPERATURE).unwrap(), &[10.0, 30.0, 50.0]);
        assert_eq!(p.ids(), &[0, 2, 4]);
        let k = p.add_interpolated(D2::point(&[1.0, 0.0]), Flags::FLUID, 0, &[(0, 0.25), (1, 0.75)]);
        assert_eq!(p.get(&TEMPERATURE).unwrap()[k], 0.25 * 10.0 + 0.75 * 30.0);
        assert_eq!(p.ids()[k], 5);
        assert_eq!(p.index_of(4), Some(2));
        assert_eq!(p.index_of(3), None);
        p.check_consistency().unwrap();
    }

    #[test]
    fn registering_a_name_twice_with_another_type_fails() {
        let mut p = Particles::<D2>::new();
        p.register(&TEMPERATURE).unwrap();
        p.register(&TEMPERATURE).unwrap();
        let e = p.register(&Attr::<u32>::new("temperature")).unwrap_err();
        assert!(matches!(e, AttrError::TypeMismatch { .. }), "{e}");
        assert!(matches!(p.get(&Attr::<f64>::new("pressure")), Err(AttrError::Missing(_))));
    }

    #[test]
    fn pair_access_reads_one_column_while_writing_another() {
        let mut p = Particles::<D2>::new();
        p.add(D2::point(&[0.0, 0.0]), Flags::FLUID, 0);
        let a = Attr::<f64>::new("a");
        let b = Attr::<f64>::new("b");
        p.register(&a).unwrap();
        p.register(&b).unwrap();
        p.get_mut(&b).unwrap()[0] = 3.0;
        let (wa, rb) = p.get_pair_mut(&a, &b).unwrap();
        wa[0] = rb[0] * 2.0;
        assert_eq!(p.get(&a).unwrap()[0], 6.0);
    }
}
