//! The `fluid` field's scene table: scheme, time integration, nonlinear solver, rheology and
//! boundary conditions, with the checks that name the offending key.

use pfem_core::scene::{BuildCtx, ConfigError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Free-surface incompressible (or weakly compressible) Navier-Stokes on the PFEM mesh, updated
/// Lagrangian with P1/P1 elements (seed sections 3.1-3.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FluidConfig {
    /// How velocity and pressure are solved: `monolithic` (coupled, sparse LU), `fractional-step`
    /// (velocity, then a pressure equation by sparse Cholesky or, with `pressure_solver`,
    /// conjugate gradients) or `explicit` (weakly
    /// compressible, no linear solve, acoustic time-step limit).
    #[serde(default)]
    pub scheme: Scheme,
    /// Time integration of the implicit schemes: `backward-euler` (first order) or `bdf2`
    /// (second order, variable step).
    #[serde(default)]
    pub time_integration: TimeIntegration,
    /// Nonlinear iterations of the monolithic scheme: `picard` (the system is rebuilt on the
    /// last iterate's geometry and viscosity) or `newton` (the Jacobian of the residual,
    /// including how the geometry and the apparent viscosity depend on the velocity, by
    /// element-wise finite differences).
    #[serde(default)]
    pub nonlinear: Nonlinear,
    /// Convergence test of the nonlinear iterations: stop when
    /// `|dv| <= tolerance * max(|v|, velocity_scale * sqrt(n))` (2-norms over the free velocity
    /// unknowns, `dv` the change over the last iteration).
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Monolithic scheme: reuse the step's first LU factorisation in the later iterations
    /// (chord iterations: Picard as `x + K_0^-1 (f - K x)`, Newton with the first Jacobian)
    /// while each contracts the change at least fourfold, and factorise again when one does
    /// not. One factorisation per step instead of one per iteration; `false` factorises every
    /// iteration (Newton then converges quadratically).
    #[serde(default = "yes")]
    pub chord: bool,
    /// Fractional step: the splitting passes per step (each a momentum solve, a pressure solve
    /// and the correction, on the geometry of the last pass). A number takes exactly that many;
    /// `1` is the classic incremental projection: the cheapest step, with a splitting error of
    /// first order in dt, as close to the finest run as the iterated splitting at the same h on
    /// the dam break (docs/validation.md, the study), but wrong once viscosity dominates the
    /// step (viscous numbers nu dt / h^2 from about 0.75 on). `"iterate"` repeats the pass
    /// until `tolerance`, up to `max_iterations`: the step then converges to the monolithic
    /// one, at 2.5 times the cost on the dam break and up to 12 times at viscous number 0.3.
    /// `"auto"` (the default) takes one pass while the step's largest element viscous number
    /// (with the apparent viscosity, and h the element's own size) stays at most 0.3, and
    /// iterates above. A step whose fixed
    /// passes fail (an element inverts, a solver breaks down) is retried iterated before it is
    /// halved.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passes: Option<Passes>,
    /// Fractional step: how each pressure iteration solves with the symmetric part of the
    /// pressure operator. `cholesky` (sparse, exact, symbolic analysis per mesh) is the fastest
    /// on 2D and small 3D meshes; its fill grows fast in 3D (the operator couples second
    /// neighbours), where `cg` (Jacobi-preconditioned conjugate gradients, matrix-free, to a
    /// relative residual of 1e-4) costs less from some 8,000 pressure unknowns on. `auto` (the
    /// default) takes `cg` for 3D meshes with at least 8,000 pressure unknowns and `cholesky`
    /// otherwise, mesh by mesh. When CG does not converge in 2,000 iterations the solve falls
    /// back to the Cholesky factor.
    #[serde(default)]
    pub pressure_solver: PressureSolver,
    /// Iteration limit per step; a step that does not converge (or inverts an element) is
    /// retried as two half steps, at most `max_cuts` times.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// Largest number of step halvings before the run stops with a diagnostic.
    #[serde(default = "default_max_cuts")]
    pub max_cuts: u32,
    /// Velocity scale in m/s of the convergence test for flows near rest (default
    /// `sqrt(|g| h)`, or 1e-3 m/s without gravity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_scale: Option<f64>,
    /// Rheology (seed section 3.4).
    #[serde(default)]
    pub rheology: RheologyConfig,
    /// Read the dynamic viscosity (Pa s) from this particle attribute, written by another field
    /// or coupler (for instance from the temperature), instead of the materials' `viscosity`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscosity_attribute: Option<String>,
    /// Quasi-incompressible implicit schemes: keep `dp/dt + K div v = 0` (seed eq. 10) with the
    /// materials' `bulk_modulus` (or `bulk_modulus` here) instead of `div v = 0`.
    #[serde(default)]
    pub quasi_incompressible: bool,
    /// Bulk modulus K in Pa, overriding the materials' (required by `explicit` when the
    /// materials give none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk_modulus: Option<f64>,
    /// Explicit scheme: linear artificial bulk viscosity `c_L` (`zeta = c_L rho c h`, c the
    /// sound speed, h the element height; Landshoff's linear term, 0.06 as in LS-DYNA). The
    /// explicit step conserves acoustic energy, so a wave released from rest rings until this
    /// damps it; 0 turns it off.
    #[serde(default = "default_bulk_viscosity")]
    pub bulk_viscosity: f64,
    /// Read the density (kg/m^3) from this particle attribute, written by another field or
    /// coupler (for instance from the temperature), instead of the materials' `density`: it
    /// weighs and accelerates the fluid; the flow stays divergence-free (the thermal expansion
    /// of the volume is not modelled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub density_attribute: Option<String>,
    /// Add the body force per unit mass (m/s^2) in this vector particle attribute, written by
    /// another field or coupler (for instance Boussinesq buoyancy from the temperature), to
    /// gravity; an element takes the mean over its non-wall nodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_force_attribute: Option<String>,
    /// Body force per unit mass in m/s^2 added to gravity, one value per axis.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub body_force: Option<Vec<f64>>,
    /// Symmetry planes (every scheme; planes normal to an axis, the normal pointing into the
    /// fluid): fluid particles on a plane (within a quarter of the local spacing: h, or a
    /// refinement zone's) keep a zero normal velocity and slide
    /// freely along it (zero tangential traction); particles that would cross it stop on it.
    /// The mesh boundary on a plane is a mirror, not a free surface (the remesher's rules for
    /// free surfaces leave it alone; the volume correction moves its particles along it).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub symmetry: Vec<PlaneSpec>,
    /// Free-slip walls (every scheme; planes normal to an axis, the normal pointing into the
    /// fluid): wall particles on the plane or behind it (within a quarter of the local
    /// spacing on the fluid side, or
    /// anywhere on the other) prescribe only the normal component of the fluid's velocity (the
    /// wall's own); the tangential component is free (zero tangential traction). Wall particles
    /// behind two such planes of different axes (corners) stay no-slip.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub free_slip: Vec<PlaneSpec>,
    /// Scale of the PSPG stabilisation parameter (1: Tezduyar's value).
    #[serde(default = "one")]
    pub stabilisation: f64,
    /// Time scale in s of the PSPG parameter (default: the step, Tezduyar's choice). Fixing it
    /// keeps the discrete operator the same for every dt, which is what a study of the time
    /// integration error needs; with the default, the stabilisation shrinks with dt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tau_time: Option<f64>,
    /// Keep isolated particles from passing through walls: a particle in free flight that
    /// would come closer than `wall_contact * h` to a wall particle loses its velocity towards
    /// the wall and slides with the rest, or stays at rest where that path too comes that close
    /// (0 turns it off).
    #[serde(default = "default_wall_contact")]
    pub wall_contact: f64,
    /// Give back the volume remeshing creates or destroys. The alpha shape adds elements no
    /// particle carried (a front's tip wetting the floor under it, a gap closing) and drops
    /// others, while the particles still carry the first mesh's volume. With this on, once the
    /// volume remeshing has created (and not yet given back) exceeds 5e-4 of the fluid's, the
    /// fluid particles are moved by the smooth potential displacement that changes the volume
    /// of each body with a free surface uniformly back by that amount, at most 0.1 h per step;
    /// particles on a symmetry plane move along it only; velocities and pressures are
    /// untouched. The remeshing's own share stays reported
    /// (`remesh_rel_change` in the summary), the volume given back is the figure
    /// `volume_given_back`. It stops once particles enter through an inlet or meshed fluid
    /// leaves the outflow domain: at those steps the remeshing's share is not known (isolated
    /// drops leaving take no volume and do not stop it).
    #[serde(default = "yes")]
    pub volume_correction: bool,
}

/// Solver of the fractional step's pressure equation (see `pressure_solver`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PressureSolver {
    /// Conjugate gradients on 3D meshes from [`AUTO_CG_UNKNOWNS`] pressure unknowns, Cholesky
    /// otherwise.
    #[default]
    Auto,
    /// Sparse Cholesky factorisation.
    Cholesky,
    /// Jacobi-preconditioned conjugate gradients.
    Cg,
}

/// Pressure unknowns from which `auto` solves a 3D mesh's pressure by conjugate gradients: the
/// crossover measured on the 3D dam break (`cargo xtask bench fluid --dim 3`, `passes = 1`,
/// one thread). At h = L/15 (about 4,000 pressure unknowns) Cholesky took 278 ms per step and
/// CG 380; at L/20 (about 8,700) 898 against 854; at L/30 16,178 against 2,612. In 2D the
/// Cholesky factor's fill stays small and it was faster on every mesh measured (2.5 x on the
/// default dam break).
pub const AUTO_CG_UNKNOWNS: usize = 8_000;

impl PressureSolver {
    /// Whether a mesh of dimension `dim` with `unknowns` pressure unknowns is solved by
    /// conjugate gradients.
    pub fn uses_cg(self, dim: usize, unknowns: usize) -> bool {
        match self {
            PressureSolver::Auto => dim == 3 && unknowns >= AUTO_CG_UNKNOWNS,
            PressureSolver::Cholesky => false,
            PressureSolver::Cg => true,
        }
    }
}

/// The fractional step's splitting passes per step (see [`FluidConfig::passes`]): a number,
/// `"auto"` or `"iterate"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Passes {
    /// Exactly this many passes.
    Fixed(usize),
    /// One of the words.
    Word(PassesWord),
}

/// The words `passes` takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum PassesWord {
    /// One pass while viscosity does not dominate the step, else iterate.
    Auto,
    /// Iterate to the tolerance.
    Iterate,
}

/// Largest element viscous number nu dt / h^2 (h the element's own size, from its measure: a
/// refinement zone's small elements count as the viscous ones they are) of a step that
/// `passes = "auto"` takes in one splitting pass. Measured on a water column collapsing (h = 0.01 m, dt = 1e-3 and 2.5e-3 s,
/// viscosity swept; `the_fractional_step_iterates_where_viscosity_dominates`): one pass ends
/// within 0.02 h of the iterated run's particles up to 0.3, and from 0.75 on it inverts
/// elements or runs away (|v| 6 m/s where the iterated step gives 7e-3).
pub const ONE_PASS_VISCOUS_NUMBER: f64 = 0.3;

/// By hand instead of `untagged`, whose error names no accepted value.
impl<'de> Deserialize<'de> for Passes {
    fn deserialize<De: serde::Deserializer<'de>>(d: De) -> Result<Self, De::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Passes;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number of passes (1, 2, ...), \"auto\" or \"iterate\"")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Passes, E> {
                usize::try_from(v)
                    .map(Passes::Fixed)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Passes, E> {
                usize::try_from(v)
                    .map(Passes::Fixed)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Unsigned(v), &self))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Passes, E> {
                match v {
                    "auto" => Ok(Passes::Word(PassesWord::Auto)),
                    "iterate" => Ok(Passes::Word(PassesWord::Iterate)),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// Velocity-pressure scheme.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// Velocity and pressure coupled in one system.
    #[default]
    Monolithic,
    /// Velocity predictor, pressure equation, velocity correction.
    FractionalStep,
    /// Weakly compressible, explicit.
    Explicit,
}

/// Time integration of the implicit schemes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TimeIntegration {
    /// First order.
    #[default]
    BackwardEuler,
    /// Second-order backward differences (variable step).
    Bdf2,
}

/// Nonlinear solver of the monolithic scheme.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Nonlinear {
    /// Fixed point on geometry and viscosity.
    #[default]
    Picard,
    /// Newton with the residual's Jacobian (element-wise finite differences).
    Newton,
}

/// A plane through `point` with normal `normal`, pointing into the fluid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    /// A point of the plane in m.
    pub point: Vec<f64>,
    /// Its normal (any length; along an axis), pointing into the fluid.
    pub normal: Vec<f64>,
    /// Only the particles inside this box (corners `min`, `max` in m) follow the plane: say, a
    /// free-slip floor between no-slip side walls whose particles also reach below it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within: Option<Limits>,
}

/// An axis-aligned box by its corners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Lower corner in m, one value per axis.
    pub min: Vec<f64>,
    /// Upper corner in m.
    pub max: Vec<f64>,
}

impl PlaneSpec {
    /// Whether the point `x` lies inside the plane's `within` box (everywhere without one).
    pub fn covers(&self, x: &[f64]) -> bool {
        self.within.as_ref().is_none_or(|b| (0..b.min.len()).all(|k| x[k] >= b.min[k] && x[k] <= b.max[k]))
    }

    /// (axis, offset, sign) when the normal lies along an axis.
    pub fn axis(&self) -> Option<(usize, f64, f64)> {
        let big: Vec<usize> = (0..self.normal.len()).filter(|&k| self.normal[k] != 0.0).collect();
        match big.as_slice() {
            [k] => Some((*k, self.point[*k], self.normal[*k].signum())),
            _ => None,
        }
    }
}

/// Rheological law: the apparent viscosity as a function of the strain rate (and pressure).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RheologyConfig {
    /// `newtonian` (seed eq. 13), `bingham` (Papanastasiou-regularised, eq. 17, with the
    /// materials' `yield_stress`), `frictional` (eq. 17 with `tau0 = c + max(p, 0) tan(phi)`,
    /// eq. 18, the materials' `friction_angle` and `cohesion` here) or `mu-i` (regularised mu(I)
    /// of Jop, Forterre and Pouliquen 2006).
    #[serde(default)]
    pub model: RheologyModel,
    /// Papanastasiou exponent m in s: `(1 - exp(-m |eps|)) / |eps|` replaces `1 / |eps|`.
    #[serde(default = "default_regularisation")]
    pub regularisation: f64,
    /// Cohesion c in Pa of the frictional model.
    #[serde(default)]
    pub cohesion: f64,
    /// mu(I): static friction coefficient mu_s.
    #[serde(default = "default_mu_s")]
    pub mu_s: f64,
    /// mu(I): limiting friction coefficient mu_2.
    #[serde(default = "default_mu_2")]
    pub mu_2: f64,
    /// mu(I): inertial number scale I_0.
    #[serde(default = "default_i0")]
    pub i0: f64,
    /// mu(I): grain diameter in m.
    #[serde(default = "default_grain")]
    pub grain_diameter: f64,
    /// mu(I): grain density in kg/m^3 (default: the material's density).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grain_density: Option<f64>,
}

impl Default for RheologyConfig {
    fn default() -> Self {
        Self {
            model: RheologyModel::Newtonian,
            regularisation: default_regularisation(),
            cohesion: 0.0,
            mu_s: default_mu_s(),
            mu_2: default_mu_2(),
            i0: default_i0(),
            grain_diameter: default_grain(),
            grain_density: None,
        }
    }
}

/// Rheological model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RheologyModel {
    /// Constant viscosity.
    #[default]
    Newtonian,
    /// Yield stress plus viscosity.
    Bingham,
    /// Pressure-dependent yield stress (Mohr-Coulomb).
    Frictional,
    /// Granular mu(I).
    MuI,
}

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_tolerance() -> f64 {
    1e-6
}
fn default_max_iterations() -> usize {
    25
}
fn default_max_cuts() -> u32 {
    6
}
fn default_bulk_viscosity() -> f64 {
    0.06
}
fn default_wall_contact() -> f64 {
    0.5
}
fn default_regularisation() -> f64 {
    1000.0
}
fn default_mu_s() -> f64 {
    0.38
}
fn default_mu_2() -> f64 {
    0.64
}
fn default_i0() -> f64 {
    0.279
}
fn default_grain() -> f64 {
    1e-3
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl FluidConfig {
    /// How the fractional step's passes end (`None` for the other schemes).
    pub fn passes(&self) -> Option<Passes> {
        (self.scheme == Scheme::FractionalStep).then(|| self.passes.unwrap_or(Passes::Word(PassesWord::Auto)))
    }

    /// The fixed number of splitting passes per step, if `passes` is a number.
    pub fn fixed_passes(&self) -> Option<usize> {
        match self.passes() {
            Some(Passes::Fixed(k)) => Some(k),
            _ => None,
        }
    }

    /// Checks values against each other and against the scene.
    pub fn check(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        if !positive(self.tolerance) || self.tolerance >= 1.0 {
            return Err(ConfigError::new("tolerance", format!("{}: must lie in (0, 1)", self.tolerance)));
        }
        if self.max_iterations == 0 {
            return Err(ConfigError::new("max_iterations", "at least one iteration"));
        }
        if self.passes.is_some() && self.scheme != Scheme::FractionalStep {
            return Err(ConfigError::new("passes", "splitting passes belong to scheme = \"fractional-step\""));
        }
        if let Some(k) = self.fixed_passes() {
            if k == 0 || k > self.max_iterations {
                return Err(ConfigError::new(
                    "passes",
                    format!("{k}: from 1 to max_iterations ({})", self.max_iterations),
                ));
            }
        }
        if self.pressure_solver == PressureSolver::Cg && self.scheme != Scheme::FractionalStep {
            return Err(ConfigError::new("pressure_solver", "a fractional-step option"));
        }
        if self.max_cuts > 30 {
            return Err(ConfigError::new("max_cuts", format!("{}: at most 30 halvings", self.max_cuts)));
        }
        if let Some(u) = self.velocity_scale {
            if !positive(u) {
                return Err(ConfigError::new("velocity_scale", format!("{u}: must be positive")));
            }
        }
        if !positive(self.stabilisation) {
            return Err(ConfigError::new("stabilisation", format!("{}: must be positive", self.stabilisation)));
        }
        if let Some(t) = self.tau_time {
            if !positive(t) {
                return Err(ConfigError::new("tau_time", format!("{t}: must be positive")));
            }
        }
        if !(self.wall_contact.is_finite() && (0.0..1.0).contains(&self.wall_contact)) {
            return Err(ConfigError::new("wall_contact", format!("{}: must lie in [0, 1)", self.wall_contact)));
        }
        if let Some(k) = self.bulk_modulus {
            if !positive(k) {
                return Err(ConfigError::new("bulk_modulus", format!("{k}: must be positive")));
            }
        }
        if !(self.bulk_viscosity.is_finite() && self.bulk_viscosity >= 0.0) {
            return Err(ConfigError::new("bulk_viscosity", format!("{}: cannot be negative", self.bulk_viscosity)));
        }
        if let Some(b) = &self.body_force {
            if b.len() != ctx.dim || b.iter().any(|x| !x.is_finite()) {
                return Err(ConfigError::new(
                    "body_force",
                    format!("{} finite values needed (the scene is {}D)", ctx.dim, ctx.dim),
                ));
            }
        }
        self.check_planes("symmetry", &self.symmetry, ctx)?;
        self.check_planes("free_slip", &self.free_slip, ctx)?;
        if self.scheme == Scheme::Explicit && self.nonlinear == Nonlinear::Newton {
            return Err(ConfigError::new("nonlinear", "the explicit scheme has no nonlinear iterations"));
        }
        if self.scheme == Scheme::FractionalStep && self.nonlinear == Nonlinear::Newton {
            return Err(ConfigError::new("nonlinear", "newton is available with scheme = \"monolithic\""));
        }
        if self.scheme == Scheme::Explicit && self.time_integration == TimeIntegration::Bdf2 {
            return Err(ConfigError::new("time_integration", "bdf2 applies to the implicit schemes"));
        }
        self.check_rheology()?;
        self.check_materials(ctx)
    }

    /// Symmetry planes and free-slip walls: axis normals; free-slip walls with the implicit
    /// schemes.
    fn check_planes(&self, key: &str, planes: &[PlaneSpec], ctx: &BuildCtx) -> Result<(), ConfigError> {
        for (k, p) in planes.iter().enumerate() {
            if p.point.len() != ctx.dim || p.normal.len() != ctx.dim {
                return Err(ConfigError::new(
                    format!("{key}[{k}]"),
                    format!("point and normal need {} values", ctx.dim),
                ));
            }
            if p.normal.iter().map(|x| x * x).sum::<f64>().sqrt() == 0.0 {
                return Err(ConfigError::new(format!("{key}[{k}].normal"), "the normal cannot be zero"));
            }
            if let Some(b) = &p.within {
                if b.min.len() != ctx.dim || b.max.len() != ctx.dim {
                    return Err(ConfigError::new(
                        format!("{key}[{k}].within"),
                        format!("min and max need {} values", ctx.dim),
                    ));
                }
                if let Some(a) =
                    (0..ctx.dim).find(|&a| b.min[a].partial_cmp(&b.max[a]) != Some(std::cmp::Ordering::Less))
                {
                    return Err(ConfigError::new(
                        format!("{key}[{k}].within.max"),
                        format!("max[{a}] = {} is not above min[{a}] = {}", b.max[a], b.min[a]),
                    ));
                }
            }
            if p.axis().is_none() {
                return Err(ConfigError::new(
                    format!("{key}[{k}].normal"),
                    "only planes normal to an axis are available (e.g. [1, 0] or [0, -1])",
                ));
            }
        }
        Ok(())
    }

    fn check_rheology(&self) -> Result<(), ConfigError> {
        let r = &self.rheology;
        if !positive(r.regularisation) {
            return Err(ConfigError::new("rheology.regularisation", format!("{}: must be positive", r.regularisation)));
        }
        if !(r.cohesion.is_finite() && r.cohesion >= 0.0) {
            return Err(ConfigError::new("rheology.cohesion", format!("{}: cannot be negative", r.cohesion)));
        }
        if r.model == RheologyModel::MuI {
            if !(r.mu_s.is_finite() && r.mu_s >= 0.0 && r.mu_2.is_finite() && r.mu_2 >= r.mu_s) {
                return Err(ConfigError::new("rheology.mu_2", "need 0 <= mu_s <= mu_2"));
            }
            if !positive(r.i0) {
                return Err(ConfigError::new("rheology.i0", format!("{}: must be positive", r.i0)));
            }
            if !positive(r.grain_diameter) {
                return Err(ConfigError::new("rheology.grain_diameter", "must be positive"));
            }
            if let Some(g) = r.grain_density {
                if !positive(g) {
                    return Err(ConfigError::new("rheology.grain_density", "must be positive"));
                }
            }
        }
        Ok(())
    }

    /// Every fluid material has what this configuration needs.
    fn check_materials(&self, ctx: &BuildCtx) -> Result<(), ConfigError> {
        for name in &ctx.fluid_materials {
            let Some(id) = ctx.materials.iter().position(|m| m == name) else { continue };
            let m = &ctx.properties[id];
            let need = |what: &str, v: Option<f64>, allow_zero: bool| -> Result<(), ConfigError> {
                match v {
                    Some(x) if x.is_finite() && (x > 0.0 || (allow_zero && x == 0.0)) => Ok(()),
                    Some(x) => {
                        Err(ConfigError::new("", format!("material `{name}` has {what} = {x}, which is not allowed")))
                    }
                    None => Err(ConfigError::new("", format!("material `{name}` needs `{what}` for this fluid"))),
                }
            };
            need("density", m.density, false)?;
            if self.viscosity_attribute.is_none() {
                need("viscosity", m.viscosity, true)?;
            }
            match self.rheology.model {
                RheologyModel::Bingham => need("yield_stress", m.yield_stress, true)?,
                RheologyModel::Frictional => need("friction_angle", m.friction_angle, true)?,
                _ => {}
            }
            if let Some(phi) = m.friction_angle {
                if self.rheology.model == RheologyModel::Frictional && phi >= 90.0 {
                    return Err(ConfigError::new(
                        "",
                        format!("material `{name}`: friction_angle {phi} must be below 90"),
                    ));
                }
            }
            let compressible = self.scheme == Scheme::Explicit || self.quasi_incompressible;
            if compressible && self.bulk_modulus.is_none() {
                need("bulk_modulus", m.bulk_modulus, false)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_solves_the_pressure_by_cg_only_on_large_3d_meshes() {
        let auto = PressureSolver::default();
        assert_eq!(auto, PressureSolver::Auto);
        assert!(!auto.uses_cg(3, AUTO_CG_UNKNOWNS - 1));
        assert!(auto.uses_cg(3, AUTO_CG_UNKNOWNS));
        assert!(!auto.uses_cg(2, 10 * AUTO_CG_UNKNOWNS), "2D keeps Cholesky");
        assert!(PressureSolver::Cg.uses_cg(2, 10));
        assert!(!PressureSolver::Cholesky.uses_cg(3, 10 * AUTO_CG_UNKNOWNS));
    }
}
