//! Frames to and from PNG files: 16-bit depth and normals, plus previews.

use std::path::Path;

use glam::DVec3;
use image::{ImageBuffer, Luma, Rgb};
use nlst::frame::{Frame, FrameImage, FrameSummary};
use nlst::scene::PreparedScene;
use nlst::trace::Outcome;
use serde::{Deserialize, Serialize};

/// What `stats.json` holds: enough to decode the PNGs, and the frame's figures.
#[derive(Serialize, Deserialize)]
struct Stats {
    scene: String,
    method: String,
    width: u32,
    height: u32,
    /// Depth of PNG value 1; 65535 is `depth_far`; 0 is no hit.
    depth_near: f64,
    depth_far: f64,
    object_size: f64,
    summary: FrameSummary,
    reentry_segments_in_hull: usize,
    hull_triangles: usize,
    hull_subdivision_levels: u32,
    /// Triangles dropped because the deformation sent a vertex beyond f32's
    /// range (or to NaN): where they were, nothing is drawn.
    hull_dropped_triangles: usize,
}

fn save<P: image::Pixel<Subpixel = S> + image::PixelWithColorType, S: image::Primitive>(
    img: ImageBuffer<P, Vec<S>>,
    path: &Path,
) -> Result<(), String>
where
    [S]: image::EncodableLayout,
{
    img.save(path).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn write_frame(dir: &Path, scene: &PreparedScene, frame: &Frame) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let image = frame.image();
    let hits = image.depth.iter().copied().filter(|d| !d.is_nan());
    let near = hits.clone().fold(f64::INFINITY, f64::min);
    let far = hits.fold(f64::NEG_INFINITY, f64::max);
    let (near, far) = if near.is_finite() { (near, far.max(near + 1e-9)) } else { (0.0, 1.0) };
    let (w, h) = (frame.width, frame.height);
    let depth = ImageBuffer::from_fn(w, h, |x, y| {
        let d = image.depth[(y * w + x) as usize];
        Luma([if d.is_nan() { 0u16 } else { 1 + ((d - near) / (far - near) * 65534.0).round() as u16 }])
    });
    let normal = ImageBuffer::from_fn(w, h, |x, y| {
        let i = (y * w + x) as usize;
        let n = if image.depth[i].is_nan() { DVec3::ZERO } else { image.normal[i] };
        let q = |v: f64| ((v.clamp(-1.0, 1.0) + 1.0) * 0.5 * 65535.0).round() as u16;
        Rgb([q(n.x), q(n.y), q(n.z)])
    });
    let mask = ImageBuffer::from_fn(w, h, |x, y| {
        Rgb(match frame.pixels[(y * w + x) as usize].outcome {
            Outcome::Miss => [0u8, 0, 0],
            Outcome::Hit => [255, 255, 255],
            Outcome::FoldOver => [255, 0, 0],
            Outcome::BudgetExhausted => [0, 0, 255],
            Outcome::Failed => [255, 255, 0],
        })
    });
    // A preview for people: headlight diffuse shading, flagged pixels in colour.
    let camera = &scene.scene.camera;
    let shaded = ImageBuffer::from_fn(w, h, |x, y| {
        let p = &frame.pixels[(y * w + x) as usize];
        match p.outcome {
            Outcome::Hit => {
                let ray = camera.ray(x, y, w, h);
                let l = p.normal.dot(-ray.dir).abs();
                let v = (40.0 + 215.0 * l) as u8;
                Rgb([v, (v as f64 * 0.92) as u8, (v as f64 * 0.8) as u8])
            }
            Outcome::Miss => Rgb([24, 26, 32]),
            Outcome::FoldOver => Rgb([230, 40, 40]),
            Outcome::BudgetExhausted => Rgb([40, 80, 230]),
            Outcome::Failed => Rgb([230, 200, 40]),
        }
    });
    save(depth, &dir.join("depth.png"))?;
    save(normal, &dir.join("normal.png"))?;
    save(mask, &dir.join("mask.png"))?;
    save(shaded, &dir.join("shaded.png"))?;
    let stats = Stats {
        scene: scene.scene.name.clone(),
        method: frame.method.clone(),
        width: w,
        height: h,
        depth_near: near,
        depth_far: far,
        object_size: scene.object_size(),
        summary: frame.summary(),
        reentry_segments_in_hull: frame.pixels.iter().filter(|p| p.stats.segments > 1).count(),
        hull_triangles: scene.hull.triangles.len(),
        hull_subdivision_levels: scene.hull.stats.levels,
        hull_dropped_triangles: scene.hull.stats.dropped_triangles,
    };
    let json = serde_json::to_string_pretty(&stats).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("stats.json"), json).map_err(|e| format!("{}: {e}", dir.display()))
}

/// Reads a render directory back; returns the frame and the object size.
pub fn read_frame(dir: &Path) -> Result<(FrameImage, f64), String> {
    let text =
        std::fs::read_to_string(dir.join("stats.json")).map_err(|e| format!("{}/stats.json: {e}", dir.display()))?;
    let stats: Stats = serde_json::from_str(&text).map_err(|e| format!("{}/stats.json: {e}", dir.display()))?;
    let open = |name: &str| image::open(dir.join(name)).map_err(|e| format!("{}/{name}: {e}", dir.display()));
    let depth = open("depth.png")?.into_luma16();
    let normal = open("normal.png")?.into_rgb16();
    if depth.dimensions() != (stats.width, stats.height) || normal.dimensions() != (stats.width, stats.height) {
        return Err(format!("{}: image sizes disagree with stats.json", dir.display()));
    }
    let span = stats.depth_far - stats.depth_near;
    let depth: Vec<f64> = depth
        .pixels()
        .map(|p| if p[0] == 0 { f64::NAN } else { stats.depth_near + (p[0] - 1) as f64 / 65534.0 * span })
        .collect();
    let normal: Vec<DVec3> = normal
        .pixels()
        .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64) / 65535.0 * 2.0 - DVec3::ONE)
        .collect();
    Ok((FrameImage { width: stats.width, height: stats.height, depth, normal }, stats.object_size))
}

/// Creates `out` and checks that a file can be written there.
pub fn check_writable(out: &Path) -> Result<(), String> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let probe = out.join(".nlst-write-check");
    std::fs::write(&probe, b"").map_err(|e| format!("{}: cannot write here: {e}", out.display()))?;
    std::fs::remove_file(&probe).map_err(|e| format!("{}: {e}", probe.display()))
}
