//! Materials that name a CoolProp fluid: constants from the committed tables
//! ([`crate::properties`]), and warnings when a scene's constant disagrees with them.

use super::errors::{SceneError, closest};
use super::load::Scene;
use crate::properties::{self, PropertyTable};
use crate::world::Material;

/// Relative difference from the table above which a given constant is reported.
pub const WARN_ABOVE: f64 = 0.02;

/// Room temperature in K, assumed for a material that is named like a tabled fluid but gives
/// no temperature.
const ROOM: f64 = 293.15;

fn slot<'a>(m: &'a mut Material, key: &str) -> &'a mut Option<f64> {
    match key {
        "density" => &mut m.density,
        "viscosity" => &mut m.viscosity,
        "conductivity" => &mut m.conductivity,
        "heat_capacity" => &mut m.heat_capacity,
        _ => &mut m.thermal_expansion,
    }
}

impl Scene {
    /// Fills the constants that materials with `fluid = "..."` do not give from the table at
    /// their temperature, and warns about given constants that differ from the table (also for
    /// materials merely named like a tabled fluid, such as `[materials.water]`).
    pub(super) fn resolve_fluids(&mut self) -> Result<(), SceneError> {
        let names: Vec<String> = self.spec.materials.keys().cloned().collect();
        for name in names {
            let m = self.spec.materials[&name].clone();
            let at = |k: &str| format!("materials.{name}.{k}");
            let (table, t, assumed): (&PropertyTable, f64, bool) = match (&m.fluid, properties::table(&name)) {
                (Some(f), _) => {
                    let table = properties::table(f).ok_or_else(|| {
                        let known = properties::fluids();
                        self.error(
                            &at("fluid"),
                            format!(
                                "no property table for `{f}` (tables: {}); name it in a scene and run `cargo xtask coolprop-tables`",
                                known.join(", ")
                            ),
                        )
                        .suggest(closest(f, known.iter().copied()))
                    })?;
                    let t = m.temperature.ok_or_else(|| {
                        self.error(
                            &format!("materials.{name}"),
                            format!("`fluid = \"{f}\"` needs `temperature` (K): the table is read there"),
                        )
                    })?;
                    (table, t, false)
                }
                (None, Some(table)) => (table, m.temperature.unwrap_or(ROOM), m.temperature.is_none()),
                (None, None) => continue,
            };
            let props = match table.at(t) {
                Ok(p) => p,
                Err(e) if m.fluid.is_some() => return Err(self.error(&at("temperature"), e)),
                Err(_) => continue,
            };
            let mut filled = m.clone();
            for (key, value) in props.named() {
                match *slot(&mut filled, key) {
                    Some(given) => {
                        let dev = (given - value).abs() / value.abs().max(1e-300);
                        if dev > WARN_ABOVE {
                            let at_t = if assumed {
                                format!("{t} K (assumed: no temperature given)")
                            } else {
                                format!("{t} K")
                            };
                            self.warnings.push(format!(
                                "{}:{}: materials.{name}.{key} = {given} differs from CoolProp's {} at {at_t}, {value:.6e}, by {:.1} %",
                                self.file.display(),
                                self.line_of(&at(key)),
                                table.fluid,
                                100.0 * dev
                            ));
                        }
                    }
                    None if m.fluid.is_some() => *slot(&mut filled, key) = Some(value),
                    None => {}
                }
            }
            self.spec.materials.insert(name, filled);
        }
        Ok(())
    }
}
