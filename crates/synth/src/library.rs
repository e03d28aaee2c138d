//! The object library: the paper's 11 BigBird products at their real sizes, and clutter.

use serde::{Deserialize, Serialize};

/// An analytic shape standing on the z = 0 plane of its local frame, centred on the z axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    /// A box of full extents `(x, y, z)` metres.
    Box {
        /// Extents, metres.
        size_m: [f32; 3],
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius, metres.
        radius_m: f32,
        /// Height, metres.
        height_m: f32,
    },
}

impl Shape {
    /// Height above the support surface, metres.
    pub fn height_m(&self) -> f32 {
        match *self {
            Shape::Box { size_m } => size_m[2],
            Shape::Cylinder { height_m, .. } => height_m,
        }
    }

    /// Half the footprint's largest extent, metres (for placement without overlap).
    pub fn footprint_radius_m(&self) -> f32 {
        match *self {
            Shape::Box { size_m } => 0.5 * (size_m[0] * size_m[0] + size_m[1] * size_m[1]).sqrt(),
            Shape::Cylinder { radius_m, .. } => radius_m,
        }
    }
}

/// One kind of object: its class name, shape, look, and whether it is evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectKind {
    /// Class name (BigBird's for the products).
    pub name: &'static str,
    /// Shape.
    pub shape: Shape,
    /// Base colour.
    pub base: [u8; 3],
    /// Label-band colour.
    pub band: [u8; 3],
    /// Number of label bands (texture frequency), so kinds differ in pattern too.
    pub bands: u32,
    /// Evaluated (a BigBird product) or clutter.
    pub evaluated: bool,
    /// Transparent to the depth sensor (the glass bottle).
    pub transparent: bool,
}

const fn product(name: &'static str, shape: Shape, base: [u8; 3], band: [u8; 3], bands: u32) -> ObjectKind {
    ObjectKind { name, shape, base, band, bands, evaluated: true, transparent: false }
}

const fn clutter(name: &'static str, shape: Shape, base: [u8; 3]) -> ObjectKind {
    ObjectKind { name, shape, base, band: base, bands: 0, evaluated: false, transparent: false }
}

const fn b(x: f32, y: f32, z: f32) -> Shape {
    Shape::Box { size_m: [x, y, z] }
}

const fn c(r: f32, h: f32) -> Shape {
    Shape::Cylinder { radius_m: r, height_m: h }
}

/// The library: the 11 evaluated products (in [`countertop_core::BIGBIRD_OBJECTS`] order),
/// then clutter.
pub fn library() -> Vec<ObjectKind> {
    let mut glass = product("coca_cola_glass_bottle", c(0.033, 0.24), [150, 60, 40], [200, 30, 30], 1);
    glass.transparent = true;
    vec![
        glass,
        product("coffee_mate_french_vanilla", c(0.045, 0.19), [235, 235, 225], [120, 70, 160], 2),
        product("honey_bunches_of_oats_honey_roasted", b(0.19, 0.07, 0.28), [240, 200, 60], [40, 110, 200], 3),
        product("hunts_sauce", c(0.04, 0.11), [200, 30, 30], [250, 250, 250], 1),
        product("mahatma_rice", b(0.14, 0.06, 0.21), [250, 250, 245], [230, 120, 20], 4),
        product(
            "nature_valley_soft_baked_oatmeal_squares_cinnamon_brown_sugar",
            b(0.19, 0.05, 0.10),
            [90, 150, 60],
            [160, 90, 40],
            2,
        ),
        product("nature_valley_sweet_and_salty_nut_almond", b(0.19, 0.05, 0.10), [90, 150, 60], [220, 190, 120], 3),
        product("palmolive_orange", b(0.09, 0.05, 0.22), [250, 140, 20], [250, 240, 200], 2),
        product("pop_secret_light_butter", b(0.14, 0.08, 0.13), [30, 60, 160], [250, 220, 40], 2),
        product("pringles_bbq", c(0.038, 0.25), [120, 40, 30], [240, 180, 60], 5),
        product("red_bull", c(0.027, 0.135), [40, 70, 160], [200, 200, 210], 3),
        clutter("bowl", c(0.08, 0.06), [230, 230, 230]),
        clutter("mug", c(0.04, 0.10), [60, 120, 120]),
        clutter("plate", c(0.12, 0.02), [245, 245, 240]),
        clutter("jar", c(0.045, 0.14), [180, 150, 90]),
        clutter("kettle", c(0.09, 0.2), [170, 170, 175]),
        clutter("cutting_board", b(0.35, 0.25, 0.02), [170, 120, 70]),
    ]
}
