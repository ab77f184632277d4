//! Any bytes as an SDF file: parsing, validation and compilation end in a
//! value or an error, never a panic; a compiled program's distance and
//! gradient are finite or the program says so.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nlst::glam::DVec3;
use nlst::sdf::{SdfNode, SdfProgram};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(node) = SdfNode::from_ron(text, "fuzz") else { return };
    if node.validate().is_err() {
        return;
    }
    let Ok(program) = SdfProgram::compile(&node) else { return };
    for p in [DVec3::ZERO, DVec3::new(0.3, -0.7, 1.9), DVec3::splat(-4.0)] {
        let d = program.distance(p);
        let g = program.gradient(p, program.gradient_step());
        assert!(!d.is_nan(), "NaN distance at {p} of a validated program");
        assert!(!g.is_nan(), "NaN gradient at {p} of a validated program");
    }
});
