//! Procedural generators a scene file can call: the extension point of the scene format.
//!
//! A generator appends grids (usually a few shared templates), materials and volumes (often
//! tens of thousands of instances of those templates) to a scene whose camera, film and lights
//! the file has already set. In a scene file each is one entry of `generators`, e.g.
//! `Cloud(particles: 2000, seed: 7)`; omitted fields take the generator's defaults.
//!
//! To add a generator: give it a `Params` type with `Serialize`, `Deserialize`,
//! `#[serde(default, deny_unknown_fields)]` and an
//! `append_to(&self, &mut Scene) -> Result<(), ModelError>`, then add one variant below and one
//! arm to [`Generator::append_to`], and document it in `docs/scene-format.md`.

use kasumi_core::{ModelError, Scene};
use serde::{Deserialize, Serialize};

use crate::{cloud, explosion, lightning};

/// One procedural generator and its parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Generator {
    /// A cumulus of noisy-sphere particles instanced from a few templates ([`cloud::Params`]).
    Cloud(cloud::Params),
    /// A branching bolt of emissive cylinder segments, optionally with point lights along its
    /// channel ([`lightning::Params`]).
    Lightning(lightning::Params),
    /// A rising, cooling fireball of temperature-carrying particles ([`explosion::Params`]).
    Explosion(explosion::Params),
}

impl Generator {
    /// Appends what the generator makes to `scene`; errors name the generator's field as the
    /// scene file spells it (`Cloud.particles`, like the parser's `generators[0].Cloud.particles`).
    pub fn append_to(&self, scene: &mut Scene) -> Result<(), ModelError> {
        let (result, module, variant) = match self {
            Self::Cloud(p) => (p.append_to(scene), "cloud", "Cloud"),
            Self::Lightning(p) => (p.append_to(scene), "lightning", "Lightning"),
            Self::Explosion(p) => (p.append_to(scene), "explosion", "Explosion"),
        };
        // The parameter types name their fields after their module (`cloud.particles`), as
        // Rust callers of `cloud::Params` see them; a scene file names the variant instead.
        result.map_err(|mut e| {
            if let Some(rest) = e.path.strip_prefix(module)
                && (rest.is_empty() || rest.starts_with(['.', '[']))
            {
                e.path = format!("{variant}{rest}");
            }
            e
        })
    }
}
