//! Timing of one convolution's forward, input-gradient and weight-gradient on the CPU backend
//! (development aid for the speed work; args: batch, then h w of the full resolution).
use burn::backend::Flex;
use burn::tensor::{ops::ConvOptions, ops::ModuleOps, Distribution, Tensor};
use std::time::Instant;

fn time<F: FnMut()>(mut f: F) -> f64 {
    f();
    let s = Instant::now();
    for _ in 0..3 {
        f();
    }
    s.elapsed().as_secs_f64() * 1000.0 / 3.0
}

pub fn main() {
    let args: Vec<usize> = crate::args()
        .skip(1)
        .map(|a| a.parse().expect("b h w"))
        .collect();
    let (b, h, w) = if args.len() == 3 {
        (args[0], args[1], args[2])
    } else {
        (6, 128, 416)
    };
    let d = Default::default();
    // (name, cin, cout, k, stride, pad, divisor of the full resolution)
    let layers = [
        ("enc conv1 7x7/2", 3, 64, 7, 2, 3, 1),
        ("layer1 3x3 64", 64, 64, 3, 1, 1, 4),
        ("layer2 3x3/2 128", 64, 128, 3, 2, 1, 4),
        ("layer4 3x3 512", 512, 512, 3, 1, 1, 32),
        ("dec 3x3 32->16 full", 32, 16, 3, 1, 0, 1),
        ("dec 3x3 16->16 full", 16, 16, 3, 1, 0, 1),
        ("dec 3x3 16->1 full", 16, 1, 3, 1, 0, 1),
        ("dec 3x3 64->32 half", 64, 32, 3, 1, 0, 2),
        ("dec 3x3 96->64 quarter", 96, 64, 3, 1, 0, 4),
    ];
    println!("| layer | fwd ms | dx ms | dw ms |");
    for (name, cin, cout, k, s, p, div) in layers {
        let (hh, ww) = (
            h / div + 2 * (p == 0) as usize,
            w / div + 2 * (p == 0) as usize,
        );
        let x = Tensor::<Flex, 4>::random([b, cin, hh, ww], Distribution::Uniform(-1.0, 1.0), &d)
            .into_primitive()
            .tensor();
        let wt = Tensor::<Flex, 4>::random([cout, cin, k, k], Distribution::Uniform(-1.0, 1.0), &d)
            .into_primitive()
            .tensor();
        let opt = ConvOptions::new([s, s], [p, p], [1, 1], 1);
        let y = Flex::conv2d(x.clone(), wt.clone(), None, opt.clone());
        let fwd = time(|| {
            let _ = Flex::conv2d(x.clone(), wt.clone(), None, opt.clone());
        });
        let dx = time(|| {
            let _ = Flex::conv2d_x_backward(x.clone(), wt.clone(), y.clone(), opt.clone());
        });
        let dw = time(|| {
            let _ = Flex::conv2d_weight_backward(x.clone(), wt.clone(), y.clone(), opt.clone());
        });
        println!("| {name} | {fwd:.1} | {dx:.1} | {dw:.1} |");
    }
}
