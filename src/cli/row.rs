//! The splat settings a row of `kasumi table` or a frame of `kasumi bench` is measured at: the
//! automatic level of detail or one fixed level, merging and culling.

use kasumi_core::Scene;
use kasumi_core::lod::{LightLevels, LodSettings};
use kasumi_core::merge::{self, MergeSettings};
use kasumi_core::pipeline::SplatSettings;

use super::render::MergeArg;

/// The splat settings a row (of `table`) or a frame (of `bench`) is measured at.
#[derive(Clone, Debug, clap::Args)]
pub struct RowSettings {
    /// Draw every instance at this voxel level in both passes (0 = full resolution) instead of
    /// the automatic level of detail.
    #[arg(long, value_name = "N")]
    pub level: Option<u32>,
    /// Occlusion culling, `off` or its ε (default: on at 0.001, as `kasumi render`).
    #[arg(long, value_parser = super::render::parse_occlusion, value_name = "off|ε")]
    pub occlusion: Option<super::render::Culling>,
    /// Instance merging, `auto`, `off` or the cells along each group's longest axis (as
    /// `kasumi render --merge`); without it `bench` merges as `kasumi render` does (unless
    /// `--level` is given) and `table` does not merge.
    #[arg(long, value_parser = super::render::parse_merge, value_name = "auto|off|CELLS")]
    pub merge: Option<MergeArg>,
}

impl RowSettings {
    /// [`splat_settings`] at the level, with the culling asked for and the merging
    /// [`Self::merge_for`] gives `scene` when no `--merge` means `default`.
    pub fn settings(&self, scene: &Scene, default: MergeArg) -> SplatSettings {
        let mut settings = splat_settings(self.level);
        if let Some(c) = self.occlusion {
            c.apply(&mut settings);
        }
        settings.merge = self.merge_for(scene, default);
        settings
    }

    /// The merge `--merge` asks for on `scene` at its film size, `default` without it.
    pub fn merge_for(&self, scene: &Scene, default: MergeArg) -> Option<MergeSettings> {
        match self.merge.unwrap_or(default) {
            MergeArg::Cells(cells) => Some(MergeSettings::with_cells(cells)),
            MergeArg::Auto => merge::auto_merge(scene, [scene.film.width, scene.film.height]),
            MergeArg::Off => None,
        }
    }
}

/// The splat settings of a row: the defaults (automatic level of detail), or every instance at
/// `level` in both passes — the view's level in the light pass too, a bias no footprint reaches
/// and no optical-depth cap, so the only bound left is `max_level`.
pub fn splat_settings(level: Option<u32>) -> SplatSettings {
    let mut settings = SplatSettings::default();
    if let Some(level) = level {
        settings.lod = Some(LodSettings {
            bias: 1e12,
            light_bias: 1e12,
            max_level: level,
            max_tau: f32::INFINITY,
            light_levels: LightLevels::SameAsView,
        });
    }
    settings
}

#[cfg(test)]
mod tests {
    use super::*;
    use kasumi_core::lod::Lod;
    use kasumi_core::test_scenes;

    #[test]
    fn a_fixed_level_draws_every_instance_at_it_in_both_passes() {
        let scene = test_scenes::many_boxes(40, 64, 48);
        let settings = splat_settings(Some(2));
        let lod = settings.lod.expect("a fixed level is a level-of-detail setting");
        assert_eq!(lod.light_levels, LightLevels::SameAsView);
        let stats = Lod::new(&scene, &lod).unwrap().apply(&scene, &scene.view(), &lod).1;
        assert_eq!(stats.per_level, vec![0, 0, 40]);
        assert_eq!(splat_settings(None), SplatSettings::default());
    }
}
