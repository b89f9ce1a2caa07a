//! Rendering a control set on a mesh seen by calibrated cameras: one ray per pixel (more
//! with antialiasing) through the camera model, the TCF colour at the first hit, and only
//! the effects the scene asks for (SPEC §5): Lambert shading, ray-traced shadows, bump
//! mapping, antialiasing, a background colour. An effect not asked for costs nothing: no
//! shadow rays without shadows, no TCF gradient without bump mapping.
//!
//! Images are linear RGB, row-major from the top-left pixel; pixel (x, y) covers
//! `[x, x+1) × [y, y+1)` in COLMAP's pixel coordinates, so its centre is (x + ½, y + ½).

pub mod camera_effects;
pub mod scene;

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use crate::colour::{Rgb, rgb_srgb_to_linear};
use crate::geometry::bvh::{Bvh, Hit, Ray};
use crate::geometry::camera::PosedCamera;
use crate::geometry::mesh::Mesh;
use crate::project::{Lambert, Photos};
use crate::tcf::{Evaluation, Scratch, Tcf, bump_normal};

pub use scene::Scene;

/// The render effects of a scene, validated (from `project.json` → `photos`).
#[derive(Debug, Clone, PartialEq)]
pub struct Effects {
    /// Lambert shading, if asked for.
    pub shading: Option<Lambert>,
    /// Shadows of the light (only with shading).
    pub shadows: bool,
    /// Bump strength in mesh units; 0 is off.
    pub bump: f64,
    /// Samples per pixel along each axis (n × n stratified samples).
    pub samples_per_axis: u32,
    /// Background, linear RGB.
    pub background: Rgb,
}

impl Effects {
    /// The effects `photos` asks for.
    pub fn from_photos(photos: &Photos) -> Self {
        Self {
            shading: photos.shading.clone(),
            shadows: photos.shadows && photos.shading.is_some(),
            bump: photos.bump,
            samples_per_axis: f64::from(photos.antialiasing).sqrt().floor().max(1.0) as u32,
            background: rgb_srgb_to_linear(photos.background),
        }
    }
}

/// Where a ray meets the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    /// World position, mesh units.
    pub position: DVec3,
    /// Unit geometric normal, turned to face the ray's origin.
    pub geometric_normal: DVec3,
    /// Unit shading normal (interpolated), on the same side as the geometric normal.
    pub shading_normal: DVec3,
    /// The hit itself.
    pub hit: Hit,
}

/// The surface point of a hit along `ray`.
pub fn surface_point(mesh: &Mesh, ray: &Ray, hit: Hit) -> SurfacePoint {
    let t = hit.triangle as usize;
    let [b1, b2] = hit.barycentric;
    let b0 = 1.0 - b1 - b2;
    let [a, b, c] = mesh.corners(t);
    // The barycentric point is more accurate than origin + t·direction far from the camera.
    let position = a * b0 + b * b1 + c * b2;
    let mut geometric = mesh.face_normal(t);
    if geometric.dot(ray.direction) > 0.0 {
        geometric = -geometric;
    }
    let [na, nb, nc] = mesh.normal_triangles[t].map(|i| mesh.normals[i as usize]);
    let mut shading = (na * b0 + nb * b1 + nc * b2).normalize_or_zero();
    if shading == DVec3::ZERO {
        shading = geometric;
    } else if shading.dot(geometric) < 0.0 {
        shading = -shading;
    }
    SurfacePoint {
        position,
        geometric_normal: geometric,
        shading_normal: shading,
        hit,
    }
}

/// Everything one render needs.
pub struct Renderer<'a> {
    /// The mesh.
    pub mesh: &'a Mesh,
    /// Its hierarchy.
    pub bvh: &'a Bvh,
    /// The texture.
    pub tcf: &'a Tcf,
    /// The effects.
    pub effects: &'a Effects,
    /// Offset of shadow-ray origins along the normal, mesh units.
    pub shadow_offset: f64,
}

/// Per-pixel geometry of one camera, from one ray through each pixel centre: what the
/// auxiliary images show.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AuxiliaryBuffers {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Camera-frame depth z of the first hit, mesh units (`None`: no hit).
    pub depth: Vec<Option<f64>>,
    /// World-frame unit shading normal at the hit (zero where nothing is hit).
    pub normal: Vec<DVec3>,
    /// TCF phase at the hit (`None` where nothing is hit or there is no phase).
    pub phase: Vec<Option<f64>>,
}

/// The rays of one image row and their first hits, kept between rows so that casting
/// them allocates nothing once the buffers have grown.
#[derive(Debug, Default)]
struct RowRays {
    /// Every sample's ray (`None`: outside the camera model's valid field).
    samples: Vec<Option<Ray>>,
    /// The rays that exist, in order, cast together.
    rays: Vec<Ray>,
    hits: Vec<Option<Hit>>,
}

impl RowRays {
    /// Casts `samples` into `bvh` in packets of neighbouring rays.
    fn cast(&mut self, bvh: &Bvh, samples: impl Iterator<Item = Option<Ray>>) {
        self.samples.clear();
        self.samples.extend(samples);
        self.rays.clear();
        self.rays.extend(self.samples.iter().flatten());
        self.hits.clear();
        self.hits.resize(self.rays.len(), None);
        bvh.first_hits(&self.rays, &mut self.hits);
    }

    /// Each sample's ray with its first hit, in the order given to [`RowRays::cast`].
    fn results(&self) -> impl Iterator<Item = (Option<&Ray>, Option<Hit>)> {
        let mut hits = self.hits.iter();
        self.samples.iter().map(move |ray| match ray {
            Some(ray) => (Some(ray), hits.next().copied().flatten()),
            None => (None, None),
        })
    }
}

/// The colours of one image row's samples, kept between rows like [`RowRays`]: surface
/// points first, then their TCF colours in groups of lanes ([`Tcf::evaluate_many`]), then
/// the light.
#[derive(Debug, Default)]
struct RowShading {
    /// Every sample's surface point (`None`: no ray, or it missed).
    surfaces: Vec<Option<SurfacePoint>>,
    /// The positions of the surface points that exist, in order.
    positions: Vec<DVec3>,
    /// The TCF at each of them.
    values: Vec<Evaluation>,
    /// Every sample's linear colour.
    colours: Vec<Rgb>,
}

/// Shadow rays start this far off the surface, relative to the mesh's size: far above
/// rounding (1e-16) and far below any feature a photograph resolves.
const SHADOW_OFFSET_RELATIVE: f64 = 1e-7;

/// The offset of shadow-ray origins along the normal for `mesh`, mesh units.
pub fn shadow_offset(mesh: &Mesh) -> f64 {
    let (lo, hi) = mesh.bounds();
    // The box diagonal, but never below rounding of the coordinates themselves.
    let size = (hi - lo)
        .length()
        .max(lo.abs().max(hi.abs()).max_element() * 1e-9);
    SHADOW_OFFSET_RELATIVE * size
}

/// The effects' light factor at a surface point seen with shading normal `normal`: 1
/// without shading, else Lambert's, the ambient term alone where the point faces away
/// from the light or (with shadows) the light is blocked in `bvh`; shadow rays start
/// `offset` off the surface.
pub fn light_factor(
    effects: &Effects,
    bvh: &Bvh,
    offset: f64,
    surface: &SurfacePoint,
    normal: DVec3,
) -> f64 {
    let Some(lambert) = &effects.shading else {
        return 1.0;
    };
    let light = lambert.light_direction();
    let lit = normal.dot(light) > 0.0
        && !(effects.shadows
            && bvh.any_hit(&Ray::new(
                surface.position + surface.geometric_normal * offset,
                light,
            )));
    if lit {
        lambert.factor(normal)
    } else {
        lambert.ambient
    }
}

impl<'a> Renderer<'a> {
    /// A renderer of `mesh` (with its hierarchy `bvh`) textured by `tcf`, with the shadow
    /// offset derived from the mesh's size.
    pub fn new(mesh: &'a Mesh, bvh: &'a Bvh, tcf: &'a Tcf, effects: &'a Effects) -> Self {
        Self {
            mesh,
            bvh,
            tcf,
            effects,
            shadow_offset: shadow_offset(mesh),
        }
    }
}

/// The rays through the centres of row `y`'s `w` pixels (`None` where the camera has none).
fn centre_rays(camera: &PosedCamera, y: usize, w: usize) -> impl Iterator<Item = Option<Ray>> + '_ {
    (0..w).map(move |x| {
        camera
            .ray(DVec2::new(x as f64 + 0.5, y as f64 + 0.5))
            .map(|(origin, direction)| Ray::new(origin, direction))
    })
}

/// Per pixel of one camera, row-major, the shading normal (facing the camera) where the
/// ray through its centre meets the mesh, cast in packets as the renderer casts them.
pub fn surface_normals(mesh: &Mesh, bvh: &Bvh, camera: &PosedCamera) -> Vec<Option<DVec3>> {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let mut normals = vec![None; w * h];
    normals
        .par_chunks_mut(w)
        .enumerate()
        .for_each_init(RowRays::default, |row_rays, (y, row)| {
            row_rays.cast(bvh, centre_rays(camera, y, w));
            for (pixel, (ray, hit)) in row.iter_mut().zip(row_rays.results()) {
                if let (Some(ray), Some(hit)) = (ray, hit) {
                    *pixel = Some(surface_point(mesh, ray, hit).shading_normal);
                }
            }
        });
    normals
}

impl Renderer<'_> {
    /// Per pixel of one camera, row-major, whether the ray through its centre meets the
    /// mesh: the `depth.is_some()` of [`Renderer::auxiliary`] without its buffers.
    pub fn coverage(&self, camera: &PosedCamera) -> Vec<bool> {
        let (w, h) = (
            camera.intrinsics.width as usize,
            camera.intrinsics.height as usize,
        );
        let mut hits = vec![false; w * h];
        hits.par_chunks_mut(w)
            .enumerate()
            .for_each_init(RowRays::default, |row_rays, (y, row)| {
                row_rays.cast(self.bvh, centre_rays(camera, y, w));
                for (pixel, (ray, hit)) in row.iter_mut().zip(row_rays.results()) {
                    *pixel = ray.is_some() && hit.is_some();
                }
            });
        hits
    }

    /// The auxiliary buffers of one camera; the phase is evaluated only when asked.
    pub fn auxiliary(&self, camera: &PosedCamera, with_phase: bool) -> AuxiliaryBuffers {
        let (w, h) = (
            camera.intrinsics.width as usize,
            camera.intrinsics.height as usize,
        );
        let (mut depth, mut normal, mut phase) = (
            vec![None; w * h],
            vec![DVec3::ZERO; w * h],
            vec![None; w * h],
        );
        depth
            .par_chunks_mut(w)
            .zip(normal.par_chunks_mut(w))
            .zip(phase.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || (Scratch::default(), RowRays::default()),
                |(scratch, row_rays), (y, ((depths, normals), phases))| {
                    row_rays.cast(self.bvh, centre_rays(camera, y, w));
                    let pixels = depths.iter_mut().zip(normals.iter_mut()).zip(phases);
                    for (((depth, normal), phase), (ray, hit)) in pixels.zip(row_rays.results()) {
                        let (Some(ray), Some(hit)) = (ray, hit) else {
                            continue;
                        };
                        let surface = surface_point(self.mesh, ray, hit);
                        *depth = Some(camera.pose.camera_from_world(surface.position).z);
                        *normal = surface.shading_normal;
                        if with_phase {
                            *phase = self
                                .tcf
                                .evaluate_with_gradient(surface.position, scratch)
                                .phase;
                        }
                    }
                },
            );
        AuxiliaryBuffers {
            width: w as u32,
            height: h as u32,
            depth,
            normal,
            phase,
        }
    }

    /// The linear colour seen along each of a row's rays (`rays`, cast), into
    /// `row.colours`: the background where a ray misses, else the TCF's colour, bent by
    /// bump mapping and lit as the effects say.
    fn shade_row(&self, rays: &RowRays, row: &mut RowShading, scratch: &mut Scratch) {
        row.surfaces.clear();
        row.surfaces
            .extend(rays.results().map(|(ray, hit)| match (ray, hit) {
                (Some(ray), Some(hit)) => Some(surface_point(self.mesh, ray, hit)),
                _ => None,
            }));
        let bump = self.effects.bump > 0.0;
        row.positions.clear();
        row.values.clear();
        if !bump {
            row.positions
                .extend(row.surfaces.iter().flatten().map(|s| s.position));
            row.values.resize(
                row.positions.len(),
                Evaluation {
                    value: 0.0,
                    colour: [0.0; 3],
                },
            );
            self.tcf
                .evaluate_many(&row.positions, &mut row.values, scratch);
        }
        let mut values = row.values.iter();
        row.colours.clear();
        for surface in &row.surfaces {
            let Some(surface) = surface else {
                row.colours.push(self.effects.background);
                continue;
            };
            let (colour, normal) = match values.next() {
                Some(e) if !bump => (e.colour, surface.shading_normal),
                _ => {
                    let e = self.tcf.evaluate_with_gradient(surface.position, scratch);
                    (
                        e.colour,
                        bump_normal(surface.shading_normal, e.value_gradient, self.effects.bump),
                    )
                }
            };
            row.colours.push(if self.effects.shading.is_none() {
                colour
            } else {
                let factor =
                    light_factor(self.effects, self.bvh, self.shadow_offset, surface, normal);
                colour.map(|c| c * factor)
            });
        }
    }

    /// Renders one camera: `width × height` linear colours, row-major from the top left.
    /// Rows are spread over the rayon pool; `on_row` is called once per finished row.
    /// Every pixel depends only on its own rays, so the image does not depend on the
    /// number of threads.
    pub fn render(&self, camera: &PosedCamera, on_row: impl Fn() + Sync) -> Vec<Rgb> {
        self.render_with_coverage(camera, on_row).0
    }

    /// [`Renderer::render`], with [`Renderer::coverage`] beside it: with an odd number of
    /// samples per axis the centre ray is one of the render's own, so no ray is cast twice
    /// (an even number casts the centre rays apart).
    pub fn render_with_coverage(
        &self,
        camera: &PosedCamera,
        on_row: impl Fn() + Sync,
    ) -> (Vec<Rgb>, Vec<bool>) {
        let (w, h) = (
            camera.intrinsics.width as usize,
            camera.intrinsics.height as usize,
        );
        let n = self.effects.samples_per_axis;
        let per_pixel = (n * n) as usize;
        // The centre sample's index among a pixel's, where there is one.
        let centre = (n % 2 == 1).then_some((n / 2 * n + n / 2) as usize);
        let mut image = vec![[0.0; 3]; w * h];
        let mut hits = vec![false; w * h];
        let samples = f64::from(n * n);
        image
            .par_chunks_mut(w)
            .zip(hits.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || {
                    (
                        Scratch::default(),
                        RowRays::default(),
                        RowShading::default(),
                    )
                },
                |(scratch, row_rays, shading), (y, (row, row_hits))| {
                    // The row's sub-pixel rays, pixel by pixel: neighbours share a packet.
                    row_rays.cast(
                        self.bvh,
                        (0..w).flat_map(|x| {
                            (0..n * n).map(move |s| {
                                let (i, j) = (s % n, s / n);
                                let sub = DVec2::new(
                                    x as f64 + (f64::from(i) + 0.5) / f64::from(n),
                                    y as f64 + (f64::from(j) + 0.5) / f64::from(n),
                                );
                                camera
                                    .ray(sub)
                                    .map(|(origin, direction)| Ray::new(origin, direction))
                            })
                        }),
                    );
                    if let Some(centre) = centre {
                        for (hit, (ray, first)) in row_hits
                            .iter_mut()
                            .zip(row_rays.results().skip(centre).step_by(per_pixel))
                        {
                            *hit = ray.is_some() && first.is_some();
                        }
                    }
                    self.shade_row(row_rays, shading, scratch);
                    for (pixel, colours) in
                        row.iter_mut().zip(shading.colours.chunks_exact(per_pixel))
                    {
                        let mut sum = [0.0; 3];
                        for colour in colours {
                            (0..3).for_each(|c| sum[c] += colour[c]);
                        }
                        *pixel = sum.map(|s| s / samples);
                    }
                    on_row();
                },
            );
        if centre.is_none() {
            hits = self.coverage(camera);
        }
        (image, hits)
    }
}
