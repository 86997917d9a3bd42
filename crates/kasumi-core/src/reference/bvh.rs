//! A bounding volume hierarchy over axis-aligned boxes, for ray queries through many
//! overlapping volumes.
//!
//! Built top-down by median split: each node's items are partitioned at the median centroid
//! along the longest axis of their centroid bounds (`select_nth_unstable`, O(n) per level,
//! O(n log n) in all), down to leaves of at most `LEAF_SIZE` items. Median splits keep the
//! tree balanced whatever the overlap (depth ⌈log₂(n / 4)⌉ + 1). Every leaf holds at least two
//! items (for n ≥ 2), so there are fewer than n nodes of 32 bytes; with each box's index and a
//! copy of its bounds in leaf order (28 bytes) that is under 60 bytes a box: memory linear in
//! the number of boxes. Nodes are stored depth first, so a node's left child is the next node
//! and only the right child's index is kept.

use glam::Vec3;

use crate::scene::Aabb;

/// Items per leaf at most.
pub(crate) const LEAF_SIZE: usize = 4;

/// One node: its bounds, and either a leaf's item range or an interior node's right child.
#[derive(Clone, Copy, Debug)]
struct Node {
    min: Vec3,
    /// Leaf: index of the first item in `Bvh::items`; interior: index of the right child.
    first: u32,
    max: Vec3,
    /// Leaf: number of items (> 0); interior: 0.
    count: u32,
}

/// A BVH over a fixed list of boxes; queries report box indices.
#[derive(Clone, Debug, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    items: Vec<u32>,
    /// `bounds[k]` is the box of `items[k]`, stored in leaf order so leaves test their items
    /// without an indirection.
    bounds: Vec<Aabb>,
}

impl Bvh {
    /// Builds the hierarchy over `boxes` (empty boxes are left out).
    #[must_use]
    pub fn build(boxes: &[Aabb]) -> Self {
        let mut items: Vec<u32> = (0..boxes.len() as u32).filter(|&i| !boxes[i as usize].is_empty()).collect();
        let mut nodes = Vec::with_capacity(2 * items.len().div_ceil(LEAF_SIZE));
        if !items.is_empty() {
            build_node(boxes, &mut items, 0, &mut nodes);
        }
        let bounds = items.iter().map(|&i| boxes[i as usize]).collect();
        Self { nodes, items, bounds }
    }

    /// Bytes held by the hierarchy.
    #[must_use]
    pub fn memory_bytes(&self) -> usize {
        self.nodes.capacity() * size_of::<Node>()
            + self.items.capacity() * size_of::<u32>()
            + self.bounds.capacity() * size_of::<Aabb>()
    }

    /// Calls `hit(i)` for every box `i` whose bounds the ray `o + t·d` crosses within
    /// `[t_min, t_max]`, in a deterministic order.
    pub fn for_each_hit(&self, o: Vec3, d: Vec3, t_min: f32, t_max: f32, mut hit: impl FnMut(u32)) {
        self.try_for_each_hit(o, d, t_min, t_max, |i| {
            hit(i);
            true
        });
    }

    /// [`Self::for_each_hit`] until `hit` returns false: the query then stops (a shadow ray
    /// that is already opaque needs no more boxes).
    pub(crate) fn try_for_each_hit(&self, o: Vec3, d: Vec3, t_min: f32, t_max: f32, mut hit: impl FnMut(u32) -> bool) {
        if self.nodes.is_empty() {
            return;
        }
        let inv_d = safe_recip(d);
        // Depth is at most ~log₂(n) + 1 < 40 for any box count that fits in memory.
        let mut stack = [0u32; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let index = stack[top];
            let node = &self.nodes[index as usize];
            let b = Aabb { min: node.min, max: node.max };
            if b.intersect(o, inv_d, t_min, t_max).is_none() {
                continue;
            }
            if node.count > 0 {
                let range = node.first as usize..(node.first + node.count) as usize;
                for (&i, b) in self.items[range.clone()].iter().zip(&self.bounds[range]) {
                    if b.intersect(o, inv_d, t_min, t_max).is_some() && !hit(i) {
                        return;
                    }
                }
            } else {
                // Right child below the left one (index + 1, depth-first order), so the left
                // subtree is visited first.
                stack[top] = node.first;
                stack[top + 1] = index + 1;
                top += 2;
            }
        }
    }
}

/// `1 / d` per component, with zero components replaced by a tiny value of the same sign so
/// slab tests never compute `0 · ∞`.
#[must_use]
pub fn safe_recip(d: Vec3) -> Vec3 {
    let fix = |v: f32| if v.abs() < 1e-20 { 1e-20f32.copysign(v) } else { v };
    Vec3::new(fix(d.x), fix(d.y), fix(d.z)).recip()
}

fn build_node(boxes: &[Aabb], items: &mut [u32], offset: usize, nodes: &mut Vec<Node>) {
    let bounds = items.iter().fold(Aabb::EMPTY, |b, &i| b.union(boxes[i as usize]));
    let at = nodes.len();
    nodes.push(Node { min: bounds.min, first: offset as u32, max: bounds.max, count: items.len() as u32 });
    if items.len() <= LEAF_SIZE {
        return;
    }
    let centroids = items.iter().fold(Aabb::EMPTY, |b, &i| b.union_point(boxes[i as usize].centre()));
    let extent = centroids.max - centroids.min;
    let axis = if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    };
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |&a, &b| {
        let ca = boxes[a as usize].centre()[axis];
        let cb = boxes[b as usize].centre()[axis];
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    let (left, right) = items.split_at_mut(mid);
    build_node(boxes, left, offset, nodes);
    let right_index = nodes.len() as u32;
    build_node(boxes, right, offset + mid, nodes);
    nodes[at].first = right_index;
    nodes[at].count = 0;
}
