//! Ray casting: a bounding volume hierarchy over a mesh's triangles, built with the binned
//! surface area heuristic, and watertight ray–triangle tests (Woop, Benthin and Wald,
//! JCGT 2013), all in f64 so that meshes in large world coordinates need no re-centring.
//!
//! Written here rather than taken from a crate: the maintained BVH crates for glam work in
//! f32 (precision loss on georeferenced meshes) and leave the triangle test to the caller;
//! a compact f64 tree with the watertight test built in is about the same amount of code.

use glam::DVec3;

use super::mesh::Mesh;

/// Bins per axis for the surface area heuristic.
const SAH_BINS: usize = 16;
/// Triangles at which a node always becomes a leaf.
const LEAF_SIZE: usize = 2;
/// Cost of a ray–box test relative to a ray–triangle test.
const TRAVERSAL_COST: f64 = 1.0;
/// Deepest tree the traversal stack holds; building stops splitting before it.
const MAX_DEPTH: usize = 60;

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    min: DVec3,
    max: DVec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: DVec3::splat(f64::INFINITY),
        max: DVec3::splat(f64::NEG_INFINITY),
    };

    fn grow(&mut self, p: DVec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    fn merge(&mut self, other: &Aabb) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// Half the surface area (the constant factor does not matter for the heuristic).
    fn half_area(&self) -> f64 {
        let d = (self.max - self.min).max(DVec3::ZERO);
        d.x * d.y + d.y * d.z + d.z * d.x
    }
}

/// A node as built: interior (`count == 0`, left child follows it, right child at
/// `offset`) or a leaf (`count` triangles from `offset` in the tree's triangle order).
#[derive(Debug, Clone, Copy)]
struct Node {
    bounds: Aabb,
    offset: u32,
    count: u32,
    axis: u8,
}

/// A reference to a subtree with its box: a leaf (`count > 0` triangles from `index` in
/// tree order) or an interior node (`count == 0`, `index` into `Bvh::inner`).
#[derive(Debug, Clone, Copy)]
struct Child {
    bounds: Aabb,
    index: u32,
    count: u32,
}

/// An interior node for traversal: both children's boxes are stored here, so one fetch
/// tests both and only boxes that the ray enters are followed.
#[derive(Debug, Clone, Copy)]
struct Inner {
    children: [Child; 2],
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the ray, in units of the direction's length.
    pub t: f64,
    /// Index of the triangle in the mesh.
    pub triangle: u32,
    /// Barycentric weights of corners 1 and 2 (corner 0 has `1 − b1 − b2`).
    pub barycentric: [f64; 2],
}

/// A ray: `origin + t · direction` for `t` in `(t_min, t_max)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    /// Origin, mesh units.
    pub origin: DVec3,
    /// Direction (need not be unit).
    pub direction: DVec3,
    /// Nearest distance accepted (exclusive).
    pub t_min: f64,
    /// Farthest distance accepted (exclusive).
    pub t_max: f64,
}

/// The hierarchy over one mesh.
#[derive(Debug, Clone)]
pub struct Bvh {
    root: Child,
    inner: Vec<Inner>,
    /// Triangle corners in tree order.
    corners: Vec<[DVec3; 3]>,
    /// Mesh index of each triangle in tree order.
    ids: Vec<u32>,
}

/// Per-ray constants of the watertight test: the dominant axis and the shear.
struct Shear {
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f64,
    sy: f64,
    sz: f64,
}

impl Shear {
    fn new(d: DVec3) -> Self {
        let a = d.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let (mut kx, mut ky) = ((kz + 1) % 3, (kz + 2) % 3);
        // Keep the winding: swap when the dominant component is negative.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Self {
            kx,
            ky,
            kz,
            sx: d[kx] / d[kz],
            sy: d[ky] / d[kz],
            sz: 1.0 / d[kz],
        }
    }
}

impl Bvh {
    /// Builds the hierarchy over every triangle of `mesh` (zero-area triangles included:
    /// they are simply never hit).
    pub fn new(mesh: &Mesh) -> Self {
        let n = mesh.triangles.len();
        let mut boxes = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for t in 0..n {
            let c = mesh.corners(t);
            let mut b = Aabb::EMPTY;
            c.iter().for_each(|p| b.grow(*p));
            boxes.push(b);
            centroids.push((b.min + b.max) * 0.5);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        let mut nodes = Vec::with_capacity(2 * n.max(1));
        build(&mut nodes, &mut order, 0, &boxes, &centroids, 0);
        let corners = order.iter().map(|&t| mesh.corners(t as usize)).collect();
        let mut inner = Vec::with_capacity(nodes.len() / 2);
        let root = if n == 0 {
            Child {
                bounds: Aabb::EMPTY,
                index: 0,
                count: 0,
            }
        } else {
            flatten(&nodes, 0, &mut inner)
        };
        Self {
            root,
            inner,
            corners,
            ids: order,
        }
    }

    /// The nearest hit along the ray, if any.
    pub fn first_hit(&self, ray: &Ray) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut t_max = ray.t_max;
        self.traverse(ray, |bvh, index, shear, t_limit| {
            if let Some((t, b)) = intersect(&bvh.corners[index], ray, shear, t_limit) {
                t_max = t;
                best = Some(Hit {
                    t,
                    triangle: bvh.ids[index],
                    barycentric: b,
                });
            }
            (false, t_max)
        });
        best
    }

    /// Whether anything lies along the ray within `(t_min, t_max)` (for shadow rays).
    pub fn any_hit(&self, ray: &Ray) -> bool {
        let mut found = false;
        self.traverse(ray, |bvh, index, shear, t_limit| {
            found = intersect(&bvh.corners[index], ray, shear, t_limit).is_some();
            (found, t_limit)
        });
        found
    }

    /// Visits the leaves' triangles, nearer boxes first; `visit(bvh, index, shear,
    /// t_max)` returns (stop, new t_max).
    fn traverse(&self, ray: &Ray, mut visit: impl FnMut(&Bvh, usize, &Shear, f64) -> (bool, f64)) {
        if self.corners.is_empty() {
            return;
        }
        let shear = Shear::new(ray.direction);
        let inv = ray.direction.recip();
        let negative = [inv.x < 0.0, inv.y < 0.0, inv.z < 0.0];
        let mut t_max = ray.t_max;
        // Visits a leaf's triangles; true when the visitor asks to stop.
        let mut leaf = |child: &Child, t_max: &mut f64| {
            for i in child.index..child.index + child.count {
                let (stop, t) = visit(self, i as usize, &shear, *t_max);
                *t_max = t;
                if stop {
                    return true;
                }
            }
            false
        };
        if slab_entry(
            &self.root.bounds,
            ray.origin,
            inv,
            negative,
            ray.t_min,
            t_max,
        )
        .is_none()
        {
            return;
        }
        if self.root.count > 0 {
            leaf(&self.root, &mut t_max);
            return;
        }
        let mut stack = [0u32; MAX_DEPTH + 4];
        stack[0] = self.root.index;
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let [a, b] = &self.inner[stack[top] as usize].children;
            let ta = slab_entry(&a.bounds, ray.origin, inv, negative, ray.t_min, t_max);
            let tb = slab_entry(&b.bounds, ray.origin, inv, negative, ray.t_min, t_max);
            let (near, far) = match (ta, tb) {
                (Some(x), Some(y)) if y < x => (Some(b), Some(a)),
                (Some(_), Some(_)) => (Some(a), Some(b)),
                (Some(_), None) => (Some(a), None),
                (None, Some(_)) => (Some(b), None),
                (None, None) => continue,
            };
            // Leaves now, nearer first; interior children onto the stack, far below near.
            for child in [near, far].into_iter().flatten() {
                if child.count > 0 && leaf(child, &mut t_max) {
                    return;
                }
            }
            for child in [far, near].into_iter().flatten() {
                if child.count == 0 {
                    stack[top] = child.index;
                    top += 1;
                }
            }
        }
    }
}

/// The traversal form of the built tree below node `i`.
fn flatten(nodes: &[Node], i: usize, inner: &mut Vec<Inner>) -> Child {
    let node = nodes[i];
    if node.count > 0 {
        return Child {
            bounds: node.bounds,
            index: node.offset,
            count: node.count,
        };
    }
    let slot = inner.len();
    inner.push(Inner {
        children: [Child {
            bounds: Aabb::EMPTY,
            index: 0,
            count: 0,
        }; 2],
    });
    let left = flatten(nodes, i + 1, inner);
    let right = flatten(nodes, node.offset as usize, inner);
    inner[slot].children = [left, right];
    Child {
        bounds: node.bounds,
        index: slot as u32,
        count: 0,
    }
}

/// Ray–box slab test over `(t_min, t_max)`: the entry distance if the ray meets the box.
/// The near and far planes of each slab are chosen by the sign of the direction
/// (`negative`), so no per-box min/max is needed. A zero direction component has an
/// infinite reciprocal; a ray lying on a slab's plane then makes 0 · ∞ = NaN, which
/// `max`/`min` ignore — the ray counts as inside that slab, so rays along a flat box's face
/// still hit.
#[inline]
fn slab_entry(
    b: &Aabb,
    origin: DVec3,
    inv: DVec3,
    negative: [bool; 3],
    t_min: f64,
    t_max: f64,
) -> Option<f64> {
    let mut enter = t_min;
    let mut exit = t_max;
    for axis in 0..3 {
        let (near, far) = if negative[axis] {
            (b.max[axis], b.min[axis])
        } else {
            (b.min[axis], b.max[axis])
        };
        enter = enter.max((near - origin[axis]) * inv[axis]);
        exit = exit.min((far - origin[axis]) * inv[axis]);
    }
    // Widen the exit by a few ulps so a ray grazing a flat box is not lost to rounding.
    (enter <= exit + 4.0 * f64::EPSILON * exit.abs()).then_some(enter)
}

/// The watertight ray–triangle test: `(t, [b1, b2])` for a hit in `(t_min, t_max)`.
fn intersect(corners: &[DVec3; 3], ray: &Ray, s: &Shear, t_max: f64) -> Option<(f64, [f64; 2])> {
    let [a, b, c] = corners.map(|p| p - ray.origin);
    let (ax, ay) = (a[s.kx] - s.sx * a[s.kz], a[s.ky] - s.sy * a[s.kz]);
    let (bx, by) = (b[s.kx] - s.sx * b[s.kz], b[s.ky] - s.sy * b[s.kz]);
    let (cx, cy) = (c[s.kx] - s.sx * c[s.kz], c[s.ky] - s.sy * c[s.kz]);
    let u = cx * by - cy * bx;
    let v = ax * cy - ay * cx;
    let w = bx * ay - by * ax;
    // Edge values of exactly 0 count as inside for both neighbours: no gaps between them.
    if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
        return None;
    }
    let det = u + v + w;
    if det == 0.0 {
        return None;
    }
    let (az, bz, cz) = (s.sz * a[s.kz], s.sz * b[s.kz], s.sz * c[s.kz]);
    let t_scaled = u * az + v * bz + w * cz;
    let t = t_scaled / det;
    if !(t > ray.t_min && t < t_max) {
        return None;
    }
    Some((t, [v / det, w / det]))
}

/// Builds the subtree over `order`, the slice of the tree-order triangle ids that starts
/// at position `start`, appending its nodes depth first.
fn build(
    nodes: &mut Vec<Node>,
    order: &mut [u32],
    start: u32,
    boxes: &[Aabb],
    centroids: &[DVec3],
    depth: usize,
) {
    let offset = nodes.len();
    let mut bounds = Aabb::EMPTY;
    let mut centre_bounds = Aabb::EMPTY;
    for &t in order.iter() {
        bounds.merge(&boxes[t as usize]);
        centre_bounds.grow(centroids[t as usize]);
    }
    nodes.push(Node {
        bounds,
        offset: start,
        count: order.len() as u32,
        axis: 0,
    });
    if order.len() <= LEAF_SIZE || depth >= MAX_DEPTH {
        return;
    }
    let Some((axis, split)) =
        best_split(order, boxes, centroids, &centre_bounds, bounds.half_area())
    else {
        return; // a leaf is cheaper, or every centroid coincides
    };
    let lo = centre_bounds.min[axis];
    let extent = centre_bounds.max[axis] - lo;
    let bin_of = |t: u32| {
        (((centroids[t as usize][axis] - lo) / extent * SAH_BINS as f64) as usize).min(SAH_BINS - 1)
    };
    let mid = partition(order, |t| bin_of(t) < split);
    if mid == 0 || mid == order.len() {
        return;
    }
    nodes[offset].count = 0;
    nodes[offset].axis = axis as u8;
    let (left, right) = order.split_at_mut(mid);
    build(nodes, left, start, boxes, centroids, depth + 1);
    nodes[offset].offset = nodes.len() as u32;
    build(
        nodes,
        right,
        start + mid as u32,
        boxes,
        centroids,
        depth + 1,
    );
}

/// The binned-SAH split (axis, first bin of the right side), if it beats a leaf.
fn best_split(
    order: &[u32],
    boxes: &[Aabb],
    centroids: &[DVec3],
    centre_bounds: &Aabb,
    parent_area: f64,
) -> Option<(usize, usize)> {
    let mut best: Option<(f64, usize, usize)> = None;
    #[allow(clippy::needless_range_loop)] // the axis indexes vectors of three types
    for axis in 0..3 {
        let lo = centre_bounds.min[axis];
        let extent = centre_bounds.max[axis] - lo;
        // No extent (or NaN): every centroid coincides along this axis.
        if extent.is_nan() || extent <= 0.0 {
            continue;
        }
        let mut bins = [(Aabb::EMPTY, 0usize); SAH_BINS];
        for &t in order {
            let b = (((centroids[t as usize][axis] - lo) / extent * SAH_BINS as f64) as usize)
                .min(SAH_BINS - 1);
            bins[b].0.merge(&boxes[t as usize]);
            bins[b].1 += 1;
        }
        // Sweep from the right for suffix areas, then from the left.
        let mut right_area = [0.0; SAH_BINS];
        let mut right_count = [0usize; SAH_BINS];
        let (mut acc, mut count) = (Aabb::EMPTY, 0);
        for i in (1..SAH_BINS).rev() {
            acc.merge(&bins[i].0);
            count += bins[i].1;
            right_area[i] = acc.half_area();
            right_count[i] = count;
        }
        let (mut acc, mut count) = (Aabb::EMPTY, 0);
        for split in 1..SAH_BINS {
            acc.merge(&bins[split - 1].0);
            count += bins[split - 1].1;
            if count == 0 || right_count[split] == 0 {
                continue;
            }
            let cost =
                acc.half_area() * count as f64 + right_area[split] * right_count[split] as f64;
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, split));
            }
        }
    }
    let (cost, axis, split) = best?;
    let leaf_cost = order.len() as f64;
    let split_cost = TRAVERSAL_COST + cost / parent_area.max(f64::MIN_POSITIVE);
    (split_cost < leaf_cost || order.len() > 64).then_some((axis, split))
}

/// Moves the elements satisfying `left` to the front; returns how many there are.
fn partition(items: &mut [u32], left: impl Fn(u32) -> bool) -> usize {
    let mut mid = 0;
    for i in 0..items.len() {
        if left(items[i]) {
            items.swap(i, mid);
            mid += 1;
        }
    }
    mid
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square in the plane z = 0 as two triangles sharing the diagonal.
    fn square() -> Mesh {
        let positions = vec![DVec3::ZERO, DVec3::X, DVec3::new(1.0, 1.0, 0.0), DVec3::Y];
        Mesh::with_computed_normals(positions, vec![[0, 1, 2], [0, 2, 3]])
    }

    fn down(x: f64, y: f64) -> Ray {
        Ray {
            origin: DVec3::new(x, y, 1.0),
            direction: -DVec3::Z,
            t_min: 0.0,
            t_max: f64::INFINITY,
        }
    }

    #[test]
    fn hits_by_hand() {
        let bvh = Bvh::new(&square());
        let hit = bvh.first_hit(&down(0.75, 0.25)).unwrap();
        assert_eq!((hit.t, hit.triangle), (1.0, 0));
        // Barycentrics reproduce the point: b0·A + b1·B + b2·C.
        let [b1, b2] = hit.barycentric;
        let p = DVec3::X * b1 + DVec3::new(1.0, 1.0, 0.0) * b2;
        assert!(
            (p - DVec3::new(0.75, 0.25, 0.0)).length() < 1e-15,
            "{b1} {b2}"
        );
        assert!(bvh.first_hit(&down(1.5, 0.5)).is_none());
        assert!(bvh.any_hit(&down(0.2, 0.7)));
        // Limits: the plane is at t = 1.
        assert!(!bvh.any_hit(&Ray {
            t_max: 0.99,
            ..down(0.5, 0.5)
        }));
        // Parallel to the plane, in it: no hit, no NaN trouble.
        assert!(
            bvh.first_hit(&Ray {
                origin: DVec3::new(-1.0, 0.5, 0.0),
                direction: DVec3::X,
                t_min: 0.0,
                t_max: 10.0
            })
            .is_none()
        );
    }

    #[test]
    fn the_shared_diagonal_and_the_border_are_watertight() {
        let bvh = Bvh::new(&square());
        for i in 0..=1000 {
            let s = f64::from(i) / 1000.0;
            assert!(bvh.any_hit(&down(s, s)), "diagonal at {s}");
            // Slanted rays through the diagonal too.
            let r = Ray {
                origin: DVec3::new(s - 0.3, s + 0.2, 1.0),
                direction: DVec3::new(0.3, -0.2, -1.0),
                t_min: 0.0,
                t_max: 2.0,
            };
            assert!(bvh.any_hit(&r), "slanted at {s}");
        }
    }
}
