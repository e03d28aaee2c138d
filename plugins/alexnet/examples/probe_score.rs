use countertop_core::{ClassSet, ObjectClass, Rgb8Image};
use countertop_plugin_alexnet::{AlexNet, AlexNetParams, Arch};
use countertop_traits::{Classifier, Context, Patch};
use std::time::Instant;
fn img(w: u32, h: u32, k: usize) -> Rgb8Image {
    let mut img = Rgb8Image::new(w, h);
    for (i, v) in img.data.iter_mut().enumerate() {
        *v = ((i * 7 + k * 31) % 251) as u8;
    }
    img
}
fn main() {
    let classes = ClassSet {
        classes: (0..11).map(|i| ObjectClass { name: format!("c{i}"), evaluated: true, transparent: false }).collect(),
    };
    let train: Vec<Patch> = (0..24).map(|k| Patch { image: img(64, 64, k), label: k % 12 }).collect();
    for lrn in [true, false] {
        let params = AlexNetParams {
            arch: Arch::AlexnetSmall,
            lrn: Some(lrn),
            batch_size: 32,
            iterations: 1,
            progress: false,
            ..Default::default()
        };
        let mut c = AlexNet::new("classifier", params).unwrap();
        c.fit(&classes, &train, &Context::new(0)).unwrap();
        let small: Vec<Rgb8Image> = (0..640).map(|k| img(64, 64, k)).collect();
        let big: Vec<Rgb8Image> = (0..640).map(|k| img(180, 150, k)).collect();
        c.score(&small[..64]).unwrap();
        let t = Instant::now();
        c.score(&small).unwrap();
        let a = t.elapsed().as_secs_f64();
        let t = Instant::now();
        c.score(&big).unwrap();
        let b = t.elapsed().as_secs_f64();
        println!("lrn {lrn}: 64x64 {:.0} img/s, 180x150 {:.0} img/s", 640.0 / a, 640.0 / b);
    }
}
