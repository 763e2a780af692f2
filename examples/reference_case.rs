//! Writes the renderer's reference case (`render::reference_case`) as text for the C
//! yardstick in `benches/c_reference/zbuffer.c`, and measures the CPU renderer on the same
//! case the same way (the median of whole batches over about two seconds): hypotheses per second and the
//! object pixels drawn, which the C program prints too. `scripts/c_reference.sh` runs both.
//!
//! `cargo run --release --example reference_case -- CROP N FILE`

use std::io::Write;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use beliefscope::render::{CpuRenderer, CropCameras, DepthCrops, Renderer, reference_case};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [crop, n, file] = args.as_slice() else {
        bail!("usage: reference_case CROP N FILE");
    };
    let (crop, n): (u32, usize) = (crop.parse()?, n.parse()?);
    let (mesh, camera, poses) = reference_case(crop, n, 7);
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(file).with_context(|| format!("cannot write {file}"))?,
    );
    writeln!(
        out,
        "{crop} {n} {} {} {} {} {} {}",
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        mesh.positions.len(),
        mesh.triangles.len()
    )?;
    for p in &mesh.positions {
        writeln!(out, "{} {} {}", p.x, p.y, p.z)?;
    }
    for t in &mesh.triangles {
        writeln!(out, "{} {} {}", t[0], t[1], t[2])?;
    }
    for pose in &poses {
        let (q, t) = (pose.rotation, pose.translation);
        writeln!(
            out,
            "{} {} {} {} {} {} {}",
            q.x, q.y, q.z, q.w, t.x, t.y, t.z
        )?;
    }
    out.flush()?;
    let mut renderer = CpuRenderer::new();
    let mut crops = DepthCrops::new();
    // The median time of a whole batch, over batches for about two seconds, as
    // `beliefscope bench` takes it (and the C program).
    let start = Instant::now();
    let mut batch_s = Vec::new();
    while batch_s.is_empty() || start.elapsed().as_secs_f64() < 2.0 {
        let t = Instant::now();
        renderer.render(&mesh, CropCameras::Shared(&camera), &poses, &mut crops)?;
        batch_s.push(t.elapsed().as_secs_f64());
    }
    batch_s.sort_by(f64::total_cmp);
    let rate = n as f64 / batch_s[batch_s.len() / 2];
    let drawn: usize = (0..n).map(|i| crops.mask_count(i)).sum();
    println!(
        "beliefscope cpu ({}): crop {crop}, {n} hypotheses, {} triangles, {} threads: {rate:.0} hypotheses/s, {drawn} object pixels",
        renderer.instructions(),
        mesh.triangles.len(),
        rayon::current_num_threads()
    );
    Ok(())
}
