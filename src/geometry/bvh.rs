//! Ray casting: a bounding volume hierarchy over a mesh's triangles, built with the binned
//! surface area heuristic, and watertight ray–triangle tests (Woop, Benthin and Wald,
//! JCGT 2013), all in f64 so that meshes in large world coordinates need no re-centring.
//!
//! Written here rather than taken from a crate: the maintained BVH crates for glam work in
//! f32 throughout (precision loss on georeferenced meshes) and leave the triangle test to the
//! caller; a compact tree with the watertight test built in is about the same amount of code.
//!
//! The traversal boxes alone are stored in f32, so an interior node with both children's
//! boxes fills one 64-byte cache line: they live in a frame normalised to the root box
//! (`(p − centre) / largest extent`), rounded outward and widened by `PAD`. A ray is
//! clipped to the root box in f64 before it enters that frame, so its f32 origin lies within
//! the box and its rounding (about 1e-7 of the extent, plus 1e-16 of the camera's distance
//! in extents) stays far below the padding: the f32 boxes never cull a triangle the f64 test
//! would hit, for cameras up to about 1e10 extents away by that bound (tested to 1e6).
//! Triangles and their test stay f64.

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
/// Outward padding of the f32 traversal boxes, in units of the root box's largest extent.
const PAD: f32 = 1.0 / 65536.0;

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
}

/// A reference to a subtree with its box: a leaf (`count > 0` triangles from `index` in
/// tree order) or an interior node (`count == 0`, `index` into `Bvh::inner`).
#[derive(Debug, Clone, Copy)]
struct Child {
    bounds: Aabb,
    index: u32,
    count: u32,
}

/// An interior node for traversal: both children's boxes are stored here (f32, in the
/// root-normalised frame, `[axis][child]`), so one cache line tests both and only boxes that
/// the ray enters are followed. Child `c` is a leaf of `count[c]` triangles from `index[c]`
/// in tree order, or (`count[c] == 0`) the interior node `index[c]`.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Inner {
    lo: [[f32; 2]; 3],
    hi: [[f32; 2]; 3],
    index: [u32; 2],
    count: [u32; 2],
}

/// The map from mesh units into the frame of the f32 boxes: `(p − centre) · scale`.
#[derive(Debug, Clone, Copy)]
struct Frame {
    centre: DVec3,
    scale: f64,
}

impl Frame {
    fn of(root: &Aabb) -> Self {
        let extent = (root.max - root.min).max_element();
        let scale = if extent.is_finite() && extent > 0.0 {
            1.0 / extent
        } else {
            1.0
        };
        Self {
            centre: (root.min + root.max) * 0.5,
            scale,
        }
    }

    /// The ray in the frame from its entry into the root box at `t_enter` (distances along
    /// it are `t − t_enter`): origin and reciprocal direction, clamped to ±[`LARGEST`].
    #[inline]
    fn local_ray(&self, ray: &Ray, t_enter: f64) -> ([f32; 3], [f32; 3]) {
        let origin = (ray.origin + ray.direction * t_enter - self.centre) * self.scale;
        let inv = (ray.direction * self.scale).recip();
        (
            [0, 1, 2].map(|a| origin[a] as f32),
            [0, 1, 2].map(|a| inv[a].clamp(-LARGEST, LARGEST) as f32),
        )
    }

    /// A box in the frame, widened by [`PAD`] (which covers the rounding to f32).
    fn padded(&self, b: &Aabb) -> ([f32; 3], [f32; 3]) {
        let lo = (b.min - self.centre) * self.scale;
        let hi = (b.max - self.centre) * self.scale;
        (
            [0, 1, 2].map(|a| lo[a] as f32 - PAD),
            [0, 1, 2].map(|a| hi[a] as f32 + PAD),
        )
    }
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

impl Ray {
    /// The whole half-line from `origin` along `direction`: `t` in `(0, ∞)`.
    pub fn new(origin: DVec3, direction: DVec3) -> Self {
        Self {
            origin,
            direction,
            t_min: 0.0,
            t_max: f64::INFINITY,
        }
    }
}

/// The hierarchy over one mesh.
#[derive(Debug, Clone)]
pub struct Bvh {
    root: Child,
    frame: Frame,
    inner: Vec<Inner>,
    /// Triangle corners in tree order.
    corners: Vec<[DVec3; 3]>,
    /// Mesh index of each triangle in tree order.
    ids: Vec<u32>,
}

/// Per-ray constants of the watertight test: the dominant axis and the shear.
#[derive(Debug, Clone, Copy)]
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
        let frame = Frame::of(&nodes[0].bounds);
        let root = if n == 0 {
            Child {
                bounds: Aabb::EMPTY,
                index: 0,
                count: 0,
            }
        } else {
            flatten(&nodes, 0, &frame, &mut inner)
        };
        Self {
            root,
            frame,
            inner,
            corners,
            ids: order,
        }
    }

    /// Where the ray enters the root box within `(t_min, t_max)`, if it does.
    #[inline]
    fn root_entry(&self, ray: &Ray, t_max: f64) -> Option<f64> {
        let inv = ray.direction.recip();
        let negative = [inv.x < 0.0, inv.y < 0.0, inv.z < 0.0];
        slab_entry(
            &self.root.bounds,
            ray.origin,
            inv,
            negative,
            ray.t_min,
            t_max,
        )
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

    /// The nearest hit along each ray, into `hits` (of the same length): the same hits as
    /// [`Bvh::first_hit`] ray by ray, found faster for coherent rays (neighbouring pixels)
    /// by walking the tree with [`PACKET`] rays at once.
    ///
    /// # Panics
    /// If `hits` and `rays` differ in length.
    pub fn first_hits(&self, rays: &[Ray], hits: &mut [Option<Hit>]) {
        assert_eq!(rays.len(), hits.len(), "one hit slot per ray");
        for (rays, hits) in rays.chunks(PACKET).zip(hits.chunks_mut(PACKET)) {
            packet_first_hits(self, rays, hits);
        }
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
        let mut t_max = ray.t_max;
        // Visits a leaf's triangles; true when the visitor asks to stop.
        let mut leaf = |index: u32, count: u32, t_max: &mut f64| {
            for i in index..index + count {
                let (stop, t) = visit(self, i as usize, &shear, *t_max);
                *t_max = t;
                if stop {
                    return true;
                }
            }
            false
        };
        let Some(t_enter) = self.root_entry(ray, t_max) else {
            return;
        };
        if self.root.count > 0 {
            leaf(self.root.index, self.root.count, &mut t_max);
            return;
        }
        let (origin, inv) = self.frame.local_ray(ray, t_enter);
        let negative = inv.map(|i| i < 0.0);
        let t_near = (ray.t_min - t_enter) as f32;
        let local = |t: f64| (t - t_enter) as f32;
        let mut stack = [0u32; MAX_DEPTH + 4];
        stack[0] = self.root.index;
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let node = &self.inner[stack[top] as usize];
            let mut enter = [t_near; 2];
            let mut exit = [local(t_max); 2];
            for axis in 0..3 {
                let (near, far) = if negative[axis] {
                    (&node.hi[axis], &node.lo[axis])
                } else {
                    (&node.lo[axis], &node.hi[axis])
                };
                for c in 0..2 {
                    enter[c] = larger(enter[c], (near[c] - origin[axis]) * inv[axis]);
                    exit[c] = smaller(exit[c], (far[c] - origin[axis]) * inv[axis]);
                }
            }
            let (near, far) = match (enter[0] <= exit[0], enter[1] <= exit[1]) {
                (true, true) if enter[1] < enter[0] => (Some(1), Some(0)),
                (true, true) => (Some(0), Some(1)),
                (true, false) => (Some(0), None),
                (false, true) => (Some(1), None),
                (false, false) => continue,
            };
            // Leaves now, nearer first; interior children onto the stack, far below near.
            for c in [near, far].into_iter().flatten() {
                if node.count[c] > 0 && leaf(node.index[c], node.count[c], &mut t_max) {
                    return;
                }
            }
            for c in [far, near].into_iter().flatten() {
                if node.count[c] == 0 {
                    stack[top] = node.index[c];
                    top += 1;
                }
            }
        }
    }
}

/// Rays walked through the tree together by [`Bvh::first_hits`].
pub const PACKET: usize = 8;

/// Up to [`PACKET`] rays through the tree at once: each interior node's boxes are tested
/// against every ray of the packet (one f32 lane each), a child is followed when any ray
/// enters it, and a leaf's triangles are tested (in f64) only for the rays that enter it.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl+avx2+fma", "x86_64+avx2+fma"))]
fn packet_first_hits(bvh: &Bvh, rays: &[Ray], hits: &mut [Option<Hit>]) {
    hits.fill(None);
    if bvh.corners.is_empty() {
        return;
    }
    // Per lane, in the boxes' frame from the ray's entry into the root box (distances
    // `t − t_enter`); a lane without a ray, or whose ray misses the root, has an empty
    // interval and never enters a box.
    let mut origin = [[0.0f32; PACKET]; 3];
    let mut inv = [[0.0f32; PACKET]; 3];
    let mut t_near = [f32::INFINITY; PACKET];
    let mut t_far = [f32::NEG_INFINITY; PACKET];
    let mut t_enter = [0.0f64; PACKET];
    let mut t_max = [f64::NEG_INFINITY; PACKET];
    let shears: [Shear; PACKET] = std::array::from_fn(|lane| {
        Shear::new(rays.get(lane).map_or(DVec3::Z, |ray| ray.direction))
    });
    for (lane, ray) in rays.iter().enumerate() {
        let Some(entry) = bvh.root_entry(ray, ray.t_max) else {
            continue;
        };
        let (o, i) = bvh.frame.local_ray(ray, entry);
        for axis in 0..3 {
            origin[axis][lane] = o[axis];
            inv[axis][lane] = i[axis];
        }
        t_enter[lane] = entry;
        t_max[lane] = ray.t_max;
        t_near[lane] = (ray.t_min - entry) as f32;
        t_far[lane] = (ray.t_max - entry) as f32;
    }
    // Tests the leaf's triangles for the lanes in `mask`.
    let leaf = |index: u32,
                count: u32,
                mask: u32,
                t_max: &mut [f64; PACKET],
                t_far: &mut [f32; PACKET],
                hits: &mut [Option<Hit>]| {
        for (lane, ray) in rays.iter().enumerate() {
            if mask & (1 << lane) == 0 {
                continue;
            }
            for i in index..index + count {
                let i = i as usize;
                if let Some((t, b)) = intersect(&bvh.corners[i], ray, &shears[lane], t_max[lane]) {
                    t_max[lane] = t;
                    t_far[lane] = (t - t_enter[lane]) as f32;
                    hits[lane] = Some(Hit {
                        t,
                        triangle: bvh.ids[i],
                        barycentric: b,
                    });
                }
            }
        }
    };
    if bvh.root.count > 0 {
        let mask = (1u32 << rays.len()) - 1;
        leaf(
            bvh.root.index,
            bvh.root.count,
            mask,
            &mut t_max,
            &mut t_far,
            hits,
        );
        return;
    }
    let mut stack = [0u32; MAX_DEPTH + 4];
    stack[0] = bvh.root.index;
    let mut top = 1;
    while top > 0 {
        top -= 1;
        let node = &bvh.inner[stack[top] as usize];
        let mut mask = [0u32; 2];
        let mut nearest = [f32::INFINITY; 2];
        for c in 0..2 {
            let mut enter = t_near;
            let mut exit = t_far;
            for axis in 0..3 {
                for lane in 0..PACKET {
                    let a = (node.lo[axis][c] - origin[axis][lane]) * inv[axis][lane];
                    let b = (node.hi[axis][c] - origin[axis][lane]) * inv[axis][lane];
                    enter[lane] = larger(enter[lane], smaller(a, b));
                    exit[lane] = smaller(exit[lane], larger(a, b));
                }
            }
            for lane in 0..PACKET {
                let inside = enter[lane] <= exit[lane];
                mask[c] |= u32::from(inside) << lane;
                nearest[c] = smaller(nearest[c], if inside { enter[lane] } else { f32::INFINITY });
            }
        }
        let order = if nearest[1] < nearest[0] {
            [1, 0]
        } else {
            [0, 1]
        };
        // Leaves now, nearer first; interior children onto the stack, far below near.
        for c in order {
            if mask[c] != 0 && node.count[c] > 0 {
                leaf(
                    node.index[c],
                    node.count[c],
                    mask[c],
                    &mut t_max,
                    &mut t_far,
                    hits,
                );
            }
        }
        for c in order.into_iter().rev() {
            if mask[c] != 0 && node.count[c] == 0 {
                stack[top] = node.index[c];
                top += 1;
            }
        }
    }
}

/// The largest finite f32, as f64: the reciprocal directions in the boxes' frame are clamped
/// to it, so a box coordinate equal to the origin's gives `0 · r = 0`, never `0 · ∞ = NaN`,
/// and the slab tests need no NaN-aware min and max (a direction component of 3e-39 instead
/// of 0 moves the ray by nothing the box padding notices).
const LARGEST: f64 = f32::MAX as f64;

/// The smaller of two floats that are never NaN (one instruction, where `f32::min` also
/// handles NaN).
#[inline(always)]
fn smaller(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// The larger of two floats that are never NaN.
#[inline(always)]
fn larger(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// The traversal form of the built tree below node `i`.
fn flatten(nodes: &[Node], i: usize, frame: &Frame, inner: &mut Vec<Inner>) -> Child {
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
        lo: [[0.0; 2]; 3],
        hi: [[0.0; 2]; 3],
        index: [0; 2],
        count: [0; 2],
    });
    let children = [
        flatten(nodes, i + 1, frame, inner),
        flatten(nodes, node.offset as usize, frame, inner),
    ];
    let entry = &mut inner[slot];
    for (c, child) in children.iter().enumerate() {
        let (lo, hi) = frame.padded(&child.bounds);
        for axis in 0..3 {
            entry.lo[axis][c] = lo[axis];
            entry.hi[axis][c] = hi[axis];
        }
        entry.index[c] = child.index;
        entry.count[c] = child.count;
    }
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
mod tests;
