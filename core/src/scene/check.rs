//! Physical and logical checks of a parsed scene: each rejected value is reported at its key with
//! the reason.

use super::errors::{SceneError, closest};
use super::load::Scene;
use super::spec::{ProbeKind, Shape};
use crate::math::{D2, D3};
use crate::remesher::{RemeshError, Remesher};

impl Scene {
    pub(super) fn check(&self) -> Result<(), SceneError> {
        let s = &self.spec;
        let dim = s.dim as usize;
        if dim != 2 && dim != 3 {
            return Err(self.error("dim", format!("{}: the dimension must be 2 or 3", s.dim)));
        }
        positive(self, "h", s.h, "the particle spacing must be positive")?;
        if let Some(g) = &s.gravity {
            length(self, "gravity", g.len(), dim)?;
        }
        // Time.
        positive(self, "time.end", s.time.end, "the end time must be positive")?;
        match (&s.time.dt, &s.time.adaptive) {
            (Some(dt), None) => positive(self, "time.dt", *dt, "the time step must be positive")?,
            (None, Some(a)) => {
                positive(self, "time.adaptive.initial", a.initial, "must be positive")?;
                positive(self, "time.adaptive.min", a.min, "must be positive")?;
                positive(self, "time.adaptive.max", a.max, "must be positive")?;
                if a.min > a.max {
                    return Err(self.error("time.adaptive.min", format!("{} is above max = {}", a.min, a.max)));
                }
                if a.initial < a.min || a.initial > a.max {
                    return Err(self.error(
                        "time.adaptive.initial",
                        format!("{} is outside [min, max] = [{}, {}]", a.initial, a.min, a.max),
                    ));
                }
                if !(a.safety > 0.0 && a.safety <= 1.0) {
                    return Err(self
                        .error("time.adaptive.safety", format!("{}: the safety factor must be in (0, 1]", a.safety)));
                }
                if !(a.growth.is_finite() && a.growth >= 1.0) {
                    return Err(self
                        .error("time.adaptive.growth", format!("{}: the growth factor must be at least 1", a.growth)));
                }
            }
            (Some(_), Some(_)) => {
                return Err(self.error("time.adaptive", "give either `dt` (fixed step) or `adaptive`, not both"));
            }
            (None, None) => {
                return Err(
                    self.error("time", "missing the time step: give `dt` (fixed, in s) or an `[time.adaptive]` table")
                );
            }
        }
        if s.time.max_steps == Some(0) {
            return Err(self.error("time.max_steps", "0 steps: give at least 1 or leave it out"));
        }
        // Output.
        for (k, v) in [
            ("frames_every", s.output.frames_every),
            ("probes_every", s.output.probes_every),
            ("checkpoint_every", s.output.checkpoint_every),
        ] {
            if let Some(v) = v {
                positive(self, &format!("output.{k}"), v, "an interval must be positive")?;
            }
        }
        if let Some(n) = &s.output.name {
            if n.is_empty() || n.contains(['/', '\\']) || n.starts_with('.') {
                return Err(self.error("output.name", format!("`{n}` is not a plain file name")));
            }
        }
        // Remeshing.
        if !s.mesh && s.remesh.is_some() {
            return Err(self.error("remesh", "remeshing needs a mesh: remove `mesh = false` or the [remesh] table"));
        }
        if let Some(r) = &s.remesh {
            let res = if dim == 2 {
                Remesher::<D2>::new(r.clone(), s.h).map(|_| ())
            } else {
                Remesher::<D3>::new(r.clone(), s.h).map(|_| ())
            };
            if let Err(RemeshError::Parameter { key, value, reason }) = res {
                return Err(self.error(&format!("remesh.{key}"), format!("{value}: {reason}")));
            }
        }
        // Materials.
        for (name, m) in &s.materials {
            let at = |k: &str| format!("materials.{name}.{k}");
            let checks: [PropertyCheck; 12] = [
                ("density", m.density, |v| v > 0.0, "the density must be positive"),
                ("viscosity", m.viscosity, |v| v >= 0.0, "the viscosity cannot be negative"),
                ("bulk_modulus", m.bulk_modulus, |v| v > 0.0, "the bulk modulus must be positive"),
                ("yield_stress", m.yield_stress, |v| v >= 0.0, "the yield stress cannot be negative"),
                (
                    "friction_angle",
                    m.friction_angle,
                    |v| (0.0..90.0).contains(&v),
                    "the friction angle must be in [0, 90) degrees",
                ),
                ("conductivity", m.conductivity, |v| v > 0.0, "the conductivity must be positive"),
                ("heat_capacity", m.heat_capacity, |v| v > 0.0, "the heat capacity must be positive"),
                ("thermal_expansion", m.thermal_expansion, |_| true, ""),
                ("surface_tension", m.surface_tension, |v| v >= 0.0, "the surface tension cannot be negative"),
                ("youngs_modulus", m.youngs_modulus, |v| v > 0.0, "Young's modulus must be positive"),
                ("poisson_ratio", m.poisson_ratio, |v| v > -1.0 && v < 0.5, "Poisson's ratio must be in (-1, 0.5)"),
                ("temperature", m.temperature, |v| v > 0.0, "a temperature in K must be positive"),
            ];
            for (k, v, ok, why) in checks {
                if let Some(v) = v {
                    if !v.is_finite() || !ok(v) {
                        return Err(
                            self.error(&at(k), format!("{v}: {}", if why.is_empty() { "must be finite" } else { why }))
                        );
                    }
                }
            }
        }
        // Bodies and regions.
        for (i, b) in s.bodies.iter().enumerate() {
            let p = format!("bodies[{i}]");
            self.check_shape(&p, &b.shape())?;
            use super::spec::BodyKind;
            match (&b.material, b.kind) {
                (None, BodyKind::Fluid | BodyKind::Solid) => {
                    return Err(self.error(
                        &p,
                        format!(
                            "a {} body needs a `material`",
                            if b.kind == BodyKind::Fluid { "fluid" } else { "solid" }
                        ),
                    ));
                }
                (Some(m), _) => self.check_material(&format!("{p}.material"), m)?,
                _ => {}
            }
            let h = b.h.unwrap_or(s.h);
            if let Some(bh) = b.h {
                positive(self, &format!("{p}.h"), bh, "the particle spacing must be positive")?;
            }
            if let Some(bx) = &b.box_ {
                for k in 0..dim.min(bx.min.len()).min(bx.max.len()) {
                    let ext = bx.max[k] - bx.min[k];
                    if ext < h {
                        let axis = ["x", "y", "z"][k];
                        return Err(self.error(
                            &format!("{p}.box"),
                            format!("the body is {ext} m thick along {axis}, less than h = {h} m: no particle fits"),
                        ));
                    }
                }
            }
            if let Some(ball) = &b.ball {
                if 2.0 * ball.radius < h {
                    return Err(self.error(
                        &format!("{p}.ball.radius"),
                        format!(
                            "a ball of diameter {} m is smaller than h = {h} m: no particle fits",
                            2.0 * ball.radius
                        ),
                    ));
                }
            }
            if let Some(v) = &b.velocity {
                length(self, &format!("{p}.velocity"), v.len(), dim)?;
            }
            if let Some(m) = &b.motion {
                if let Some(v) = &m.velocity {
                    length(self, &format!("{p}.motion.velocity"), v.len(), dim)?;
                }
                if let Some(a) = &m.amplitude {
                    length(self, &format!("{p}.motion.amplitude"), a.len(), dim)?;
                    match m.frequency {
                        Some(f) => {
                            positive(self, &format!("{p}.motion.frequency"), f, "the frequency must be positive")?
                        }
                        None => {
                            return Err(
                                self.error(&format!("{p}.motion"), "a harmonic `amplitude` needs a `frequency`")
                            );
                        }
                    }
                }
            }
        }
        self.check_open_boundaries()?;
        for (i, r) in s.regions.iter().enumerate() {
            let p = format!("regions[{i}]");
            self.check_shape(&p, &r.shape())?;
            if let Some(v) = &r.velocity {
                length(self, &format!("{p}.velocity"), v.len(), dim)?;
            }
        }
        // Probes.
        let mut names = std::collections::BTreeSet::new();
        for (i, pr) in s.probes.iter().enumerate() {
            let p = format!("probes[{i}]");
            if pr.name.is_empty() || pr.name == "time" || pr.name.contains([',', '\n', '"']) {
                return Err(self.error(
                    &format!("{p}.name"),
                    format!("`{}` cannot be a column name (empty, `time`, or with a comma or quote)", pr.name),
                ));
            }
            if !names.insert(pr.name.clone()) {
                return Err(self.error(&format!("{p}.name"), format!("two probes are called `{}`", pr.name)));
            }
            let needs_attr = matches!(pr.kind, ProbeKind::Point | ProbeKind::Max | ProbeKind::Min | ProbeKind::Mean);
            if needs_attr && pr.attribute.is_none() {
                return Err(self.error(&p, format!("a `{}` probe needs an `attribute`", kind_name(pr.kind))));
            }
            if pr.kind == ProbeKind::Point {
                match &pr.at {
                    None => return Err(self.error(&p, "a `point` probe needs `at` (its position)")),
                    Some(a) => length(self, &format!("{p}.at"), a.len(), dim)?,
                }
            }
            if pr.kind == ProbeKind::Figure {
                if pr.figure.is_none() {
                    return Err(self
                        .error(&p, "a `figure` probe needs `figure` (`<field>.<key>`, e.g. `thermal.heat_flow.hot`)"));
                }
                let others = [
                    ("attribute", pr.attribute.is_some()),
                    ("component", pr.component.is_some()),
                    ("at", pr.at.is_some()),
                    ("axis", pr.axis.is_some()),
                    ("material", pr.material.is_some()),
                ];
                if let Some((key, _)) = others.iter().find(|x| x.1) {
                    return Err(self.error(&format!("{p}.{key}"), "a `figure` probe reads a field figure only"));
                }
            } else if pr.figure.is_some() {
                return Err(self.error(
                    &format!("{p}.figure"),
                    format!("only a `figure` probe reads a field figure, not a `{}` probe", kind_name(pr.kind)),
                ));
            }
            if pr.kind == ProbeKind::Front {
                match pr.axis {
                    None => return Err(self.error(&p, "a `front` probe needs an `axis`")),
                    Some(a) if a.index() >= dim => {
                        return Err(self.error(&format!("{p}.axis"), format!("axis z does not exist in {dim}D")));
                    }
                    _ => {}
                }
            }
            if let Some(m) = &pr.material {
                self.check_material(&format!("{p}.material"), m)?;
            }
        }
        // Plugins.
        let ctx = self.build_ctx();
        for (i, f) in self.fields.iter().enumerate() {
            f.config.validate(&ctx).map_err(|e| self.error(&plugin_path("fields", i, &e.key), e.reason))?;
        }
        for (i, c) in self.couplers.iter().enumerate() {
            c.config.validate(&ctx).map_err(|e| self.error(&plugin_path("couplers", i, &e.key), e.reason))?;
        }
        Ok(())
    }

    /// Inlets (material, box, velocity along one axis, room for a row of particles) and the
    /// domain box.
    fn check_open_boundaries(&self) -> Result<(), SceneError> {
        let s = &self.spec;
        let dim = s.dim as usize;
        let as_shape = |b: &super::spec::BoxShape| Shape { box_: Some(b.clone()), ..Shape::default() };
        if let Some(d) = &s.domain {
            length(self, "domain.min", d.min.len(), dim)?;
            length(self, "domain.max", d.max.len(), dim)?;
            if let Some(k) = (0..dim).find(|&k| d.min[k].partial_cmp(&d.max[k]) != Some(std::cmp::Ordering::Less)) {
                return Err(
                    self.error("domain.max", format!("max[{k}] = {} is not above min[{k}] = {}", d.max[k], d.min[k]))
                );
            }
        }
        for (i, inlet) in s.inlets.iter().enumerate() {
            let p = format!("inlets[{i}]");
            self.check_material(&format!("{p}.material"), &inlet.material)?;
            self.check_shape(&p, &as_shape(&inlet.box_))?;
            length(self, &format!("{p}.velocity"), inlet.velocity.len(), dim)?;
            let along: Vec<usize> = (0..dim).filter(|&k| inlet.velocity[k] != 0.0).collect();
            if along.len() != 1 || !inlet.velocity.iter().all(|v| v.is_finite()) {
                return Err(self.error(
                    &format!("{p}.velocity"),
                    "the velocity must be finite and along one axis (one non-zero component)",
                ));
            }
            for k in 0..dim {
                let ext = inlet.box_.max[k] - inlet.box_.min[k];
                if ext < s.h {
                    return Err(self.error(
                        &format!("{p}.box"),
                        format!("the inlet is {ext} m long along {}, less than h = {} m", ["x", "y", "z"][k], s.h),
                    ));
                }
            }
        }
        Ok(())
    }

    /// A material the scene defines, or an error at `key` listing them (with a suggestion).
    fn check_material(&self, key: &str, m: &str) -> Result<(), SceneError> {
        let names = &self.spec.materials;
        if names.contains_key(m) {
            return Ok(());
        }
        Err(self
            .error(
                key,
                format!("no material `{m}` (defined: {})", names.keys().cloned().collect::<Vec<_>>().join(", ")),
            )
            .suggest(closest(m, names.keys().map(String::as_str))))
    }

    fn check_shape(&self, p: &str, sh: &Shape) -> Result<(), SceneError> {
        let dim = self.spec.dim as usize;
        let given = [sh.box_.is_some(), sh.ball.is_some(), sh.polygon.is_some(), sh.mesh.is_some()]
            .iter()
            .filter(|&&g| g)
            .count();
        if given != 1 {
            return Err(
                self.error(p, format!("give exactly one shape: `box`, `ball`, `polygon` or `mesh` ({given} given)"))
            );
        }
        if let Some(b) = &sh.box_ {
            length(self, &format!("{p}.box.min"), b.min.len(), dim)?;
            length(self, &format!("{p}.box.max"), b.max.len(), dim)?;
            if let Some(k) = (0..dim).find(|&k| b.min[k].partial_cmp(&b.max[k]) != Some(std::cmp::Ordering::Less)) {
                return Err(self.error(
                    &format!("{p}.box.max"),
                    format!("max[{k}] = {} is not above min[{k}] = {}", b.max[k], b.min[k]),
                ));
            }
        }
        if let Some(b) = &sh.ball {
            length(self, &format!("{p}.ball.center"), b.center.len(), dim)?;
            positive(self, &format!("{p}.ball.radius"), b.radius, "the radius must be positive")?;
        }
        if let Some(pg) = &sh.polygon {
            if dim != 2 {
                return Err(self.error(&format!("{p}.polygon"), "polygons are 2D shapes; use `mesh` for 3D regions"));
            }
            if pg.points.len() < 3 {
                return Err(self.error(
                    &format!("{p}.polygon.points"),
                    format!("{} points do not make a polygon", pg.points.len()),
                ));
            }
        }
        Ok(())
    }
}

/// A material property check: key, value, acceptance test, reason when rejected.
type PropertyCheck<'a> = (&'a str, Option<f64>, fn(f64) -> bool, &'a str);

fn kind_name(k: ProbeKind) -> &'static str {
    match k {
        ProbeKind::Point => "point",
        ProbeKind::Front => "front",
        ProbeKind::Volume => "volume",
        ProbeKind::Mass => "mass",
        ProbeKind::KineticEnergy => "kinetic-energy",
        ProbeKind::Max => "max",
        ProbeKind::Min => "min",
        ProbeKind::Mean => "mean",
        ProbeKind::Count => "count",
        ProbeKind::Figure => "figure",
    }
}

fn plugin_path(list: &str, i: usize, key: &str) -> String {
    if key.is_empty() { format!("{list}[{i}]") } else { format!("{list}[{i}].{key}") }
}

fn positive(s: &Scene, key: &str, v: f64, why: &str) -> Result<(), SceneError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(s.error(key, format!("{v}: {why}"))) }
}

fn length(s: &Scene, key: &str, got: usize, dim: usize) -> Result<(), SceneError> {
    if got == dim { Ok(()) } else { Err(s.error(key, format!("{got} values given, the scene is {dim}D"))) }
}
