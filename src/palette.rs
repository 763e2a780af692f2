//! The colours every front end draws trackers and weights with: recordings, the debugger
//! and the sweeps' plots.

/// A colour per tracker (by its position in a run), distinct for the first twelve (the
/// nine trackers of `eval`'s default all differ); the recordings, the debugger and
/// `eval`'s plots use the same ones.
pub fn tracker_rgb(index: usize) -> [u8; 3] {
    const COLOURS: [[u8; 3]; 12] = [
        [230, 120, 20],
        [40, 120, 230],
        [200, 40, 160],
        [20, 180, 180],
        [150, 90, 40],
        [120, 60, 220],
        [200, 200, 30],
        [90, 90, 90],
        [30, 150, 60],
        [220, 50, 50],
        [110, 180, 250],
        [240, 150, 190],
    ];
    COLOURS[index % COLOURS.len()]
}

/// A dark-to-bright ramp (blue → magenta → orange → yellow) for a weight in `[0, 1]`
/// relative to the largest.
pub fn weight_rgb(relative_weight: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 4] = [
        [30.0, 30.0, 110.0],
        [170.0, 40.0, 140.0],
        [245.0, 130.0, 40.0],
        [250.0, 240.0, 90.0],
    ];
    let x = if relative_weight.is_finite() {
        relative_weight.clamp(0.0, 1.0)
    } else {
        0.0
    } * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let mix = |k: usize| (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k])).round() as u8;
    [mix(0), mix(1), mix(2)]
}
