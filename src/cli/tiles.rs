//! The fixed reference tiles of `kasumi table` and `kasumi study`: where a converged reference
//! of a large scene is rendered instead of the whole film (it costs seconds a pixel there), and
//! the strip image both methods are compared on.

use glam::{Vec2, Vec3};
use kasumi_core::Image;
use kasumi_core::Scene;

/// Film rectangle `[x0, y0, x1, y1]` covered by the projection of the corners of `scene`'s
/// bounds, clamped to the film; the whole film when a corner is behind the camera.
pub fn covered_rect(scene: &Scene) -> [u32; 4] {
    let view = scene.view();
    let (w, h) = (scene.film.width, scene.film.height);
    let b = scene.bounds();
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for c in b.corners() {
        match view.project(c) {
            Some((p, _)) => {
                lo = lo.min(p);
                hi = hi.max(p);
            }
            None => return [0, 0, w, h],
        }
    }
    let clamp = |v: f32, n: u32| v.clamp(0.0, n as f32) as u32;
    let r = [clamp(lo.x.floor(), w), clamp(lo.y.floor(), h), clamp(hi.x.ceil(), w), clamp(hi.y.ceil(), h)];
    if r[0] < r[2] && r[1] < r[3] { r } else { [0, 0, w, h] }
}

/// The fixed reference tiles: a `n × n` grid of `s`-pixel squares centred in the cells of the
/// same grid over `rect`, each clamped into the film.
pub fn tiles(rect: [u32; 4], n: u32, s: u32, film: [u32; 2]) -> Vec<[u32; 4]> {
    let [x0, y0, x1, y1] = rect.map(|v| v as f32);
    let s = s.min(film[0]).min(film[1]);
    let mut out = Vec::with_capacity((n * n) as usize);
    for j in 0..n {
        for i in 0..n {
            let cx = x0 + (x1 - x0) * (i as f32 + 0.5) / n as f32;
            let cy = y0 + (y1 - y0) * (j as f32 + 0.5) / n as f32;
            let tx = ((cx - 0.5 * s as f32).round().max(0.0) as u32).min(film[0] - s);
            let ty = ((cy - 0.5 * s as f32).round().max(0.0) as u32).min(film[1] - s);
            out.push([tx, ty, tx + s, ty + s]);
        }
    }
    out
}

/// Tiles laid on the scene's non-absorbing emitters (a lightning channel), which a grid over
/// the whole scene misses: `n` of `s`-pixel squares centred on the projected centres of the
/// emitting volumes at evenly spaced ranks of the scene's volume list (`(k + ½)·m/n` of `m`),
/// clamped into the film. None when the scene has no such volume.
pub fn emitter_tiles(scene: &Scene, n: u32, s: u32, film: [u32; 2]) -> Vec<[u32; 4]> {
    let view = scene.view();
    let emitters: Vec<Vec2> = scene
        .volumes
        .iter()
        .filter(|v| !scene.material_of(v).absorbs())
        .filter_map(|v| view.project(v.transform.to_world(Vec3::splat(0.5))).map(|(p, _)| p))
        .collect();
    if emitters.is_empty() {
        return Vec::new();
    }
    let s = s.min(film[0]).min(film[1]);
    (0..n)
        .map(|k| {
            let p = emitters[((k as f32 + 0.5) * emitters.len() as f32 / n as f32) as usize];
            let clamp = |c: f32, n: u32| ((c - 0.5 * s as f32).round().max(0.0) as u32).min(n - s);
            let (tx, ty) = (clamp(p.x, film[0]), clamp(p.y, film[1]));
            [tx, ty, tx + s, ty + s]
        })
        .collect()
}

/// The pixels of `tiles` of `image`, side by side in one strip (tiles of equal size).
pub fn strip(image: &Image, tiles: &[[u32; 4]]) -> Image {
    let s = tiles[0][2] - tiles[0][0];
    let mut out = Image::new(s * tiles.len() as u32, s);
    for (k, &[x0, y0, _, _]) in tiles.iter().enumerate() {
        for y in 0..s {
            for x in 0..s {
                out.set(k as u32 * s + x, y, image.get(x0 + x, y0 + y));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use kasumi_core::test_scenes;

    #[test]
    fn tiles_stay_in_the_film() {
        let t = tiles([0, 0, 20, 10], 3, 8, [20, 10]);
        assert_eq!(t.len(), 9);
        assert!(t.iter().all(|&[x0, y0, x1, y1]| x1 - x0 == 8 && y1 - y0 == 8 && x1 <= 20 && y1 <= 10));
    }

    #[test]
    fn emitter_tiles_sit_on_the_emitters_and_only_where_there_are_some() {
        let scene = test_scenes::emissive_in_scattering(64, 48);
        let view = scene.view();
        let t = emitter_tiles(&scene, 3, 8, [64, 48]);
        assert_eq!(t.len(), 3);
        let on_an_emitter = |&[x0, y0, x1, y1]: &[u32; 4]| {
            scene.volumes.iter().filter(|v| !scene.material_of(v).absorbs()).any(|v| {
                view.project(v.transform.to_world(Vec3::splat(0.5))).is_some_and(|(p, _)| {
                    (x0 as f32..=x1 as f32).contains(&p.x) && (y0 as f32..=y1 as f32).contains(&p.y)
                })
            })
        };
        assert!(t.iter().all(|r| r[2] - r[0] == 8 && r[3] - r[1] == 8 && r[2] <= 64 && r[3] <= 48 && on_an_emitter(r)));
        assert!(emitter_tiles(&test_scenes::many_boxes(40, 64, 48), 3, 8, [64, 48]).is_empty());
    }
}
