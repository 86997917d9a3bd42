//! A minimal OpenVDB writer for tests (shared by `vdb_files.rs` and kasumi-scenes'
//! `vdb_scenes.rs`, which includes this file by path).

use glam::IVec3;

/// A lower node's leaves (index in the node, index in `leaves`) and tiles (index, value).
type Lower = (Vec<(usize, usize)>, Vec<(usize, f32)>);

/// A minimal uncompressed OpenVDB file (version 222) holding one float fog grid "density"
/// with voxel size 0.5 and no translation: `leaves` (origin, 512 values `z` fastest; voxels
/// with a value > 0 are active) and active lower-node tiles of 8³ `tiles` (origin, value),
/// all inside the root child at the origin (indices 0 to 4095). Returns the bytes and the
/// offset of the descriptor's three grid offsets.
pub fn write_vdb(leaves: &[(IVec3, Vec<f32>)], tiles: &[(IVec3, f32)]) -> (Vec<u8>, usize) {
    fn string(out: &mut Vec<u8>, s: &str) {
        out.extend_from_slice(&(s.len() as u32).to_le_bytes());
        out.extend_from_slice(s.as_bytes());
    }
    fn words(out: &mut Vec<u8>, m: &[u64]) {
        m.iter().for_each(|w| out.extend_from_slice(&w.to_le_bytes()));
    }
    fn values(out: &mut Vec<u8>, v: &[f32]) {
        out.push(0); // NO_MASK_OR_INACTIVE_VALS: uncompressed, every value stored
        v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    let set = |m: &mut [u64], i: usize| m[i / 64] |= 1 << (i % 64);
    let upper_index = |o: IVec3| (((o.x >> 7) * 32 + (o.y >> 7)) * 32 + (o.z >> 7)) as usize;
    let lower_index = |o: IVec3| ((((o.x & 127) >> 3) * 16 + ((o.y & 127) >> 3)) * 16 + ((o.z & 127) >> 3)) as usize;
    // Lower nodes by upper index, each with its leaves and tiles by lower index.
    let mut lowers: std::collections::BTreeMap<usize, Lower> = Default::default();
    for (k, (o, _)) in leaves.iter().enumerate() {
        lowers.entry(upper_index(*o)).or_default().0.push((lower_index(*o), k));
    }
    for &(o, v) in tiles {
        lowers.entry(upper_index(o)).or_default().1.push((lower_index(o), v));
    }
    let mut out = Vec::new();
    out.extend_from_slice(&0x5644_4220u64.to_le_bytes());
    out.extend_from_slice(&222u32.to_le_bytes());
    out.extend_from_slice(&9u32.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.push(1);
    out.extend_from_slice(b"00000000-0000-0000-0000-000000000000");
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&1i32.to_le_bytes());
    string(&mut out, "density");
    string(&mut out, "Tree_float_5_4_3");
    string(&mut out, "");
    let pos_at = out.len();
    out.extend_from_slice(&[0; 24]);
    let grid_pos = out.len();
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&1u32.to_le_bytes());
    string(&mut out, "class");
    string(&mut out, "string");
    string(&mut out, "fog volume");
    string(&mut out, "ScaleTranslateMap");
    for v in [0.0, 0.0, 0.0, 0.5, 0.5, 0.5].into_iter().chain([0.0; 12]) {
        out.extend_from_slice(&f64::to_le_bytes(v));
    }
    out.extend_from_slice(&1i32.to_le_bytes());
    out.extend_from_slice(&0f32.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&1u32.to_le_bytes());
    out.extend_from_slice(&[0; 12]);
    let mut child5 = vec![0u64; 512];
    lowers.keys().for_each(|&i| set(&mut child5, i));
    words(&mut out, &child5);
    words(&mut out, &[0u64; 512]);
    values(&mut out, &[0.0; 32768]);
    let mut order = Vec::new();
    for (kids, tiles) in lowers.values_mut() {
        kids.sort_unstable();
        let (mut child4, mut value4, mut tile_values) = (vec![0u64; 64], vec![0u64; 64], vec![0.0; 4096]);
        kids.iter().for_each(|&(i, _)| set(&mut child4, i));
        for &(i, v) in tiles.iter() {
            set(&mut value4, i);
            tile_values[i] = v;
        }
        words(&mut out, &child4);
        words(&mut out, &value4);
        values(&mut out, &tile_values);
        let mask = |v: &[f32]| {
            let mut m = [0u64; 8];
            (0..512).filter(|&i| v[i] > 0.0).for_each(|i| set(&mut m, i));
            m
        };
        for &(_, k) in kids.iter() {
            words(&mut out, &mask(&leaves[k].1));
            order.push(k);
        }
    }
    let block_pos = out.len();
    for k in order {
        let v = &leaves[k].1;
        let mut m = [0u64; 8];
        (0..512).filter(|&i| v[i] > 0.0).for_each(|i| set(&mut m, i));
        words(&mut out, &m);
        values(&mut out, v);
    }
    let end_pos = out.len();
    for (k, p) in [grid_pos, block_pos, end_pos].into_iter().enumerate() {
        out[pos_at + 8 * k..pos_at + 8 * k + 8].copy_from_slice(&(p as i64).to_le_bytes());
    }
    (out, pos_at)
}

/// Two leaves at opposite corners of a 1000³ index box and one 8³ tile beside the first.
pub fn mostly_empty() -> (Vec<u8>, usize) {
    let mut a = vec![0.0; 512];
    a[0] = 1.0;
    let mut b = vec![0.0; 512];
    b[511] = 0.5;
    write_vdb(&[(IVec3::ZERO, a), (IVec3::splat(992), b)], &[(IVec3::new(0, 0, 8), 0.25)])
}
