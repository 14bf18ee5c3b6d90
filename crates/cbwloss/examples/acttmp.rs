//! throwaway: timing of elu, sigmoid, max_pool2d at inference shapes (not committed)
use burn::backend::Flex;
use burn::tensor::{Distribution, Tensor, TensorData};
use std::time::Instant;

fn best<F: FnMut() -> f64>(n: usize, mut f: F) -> f64 {
    (0..n).map(|_| f()).fold(f64::MAX, f64::min)
}

fn main() {
    let d = Default::default();
    let reps: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(30);
    let sizes: [(usize, usize); 2] = [(256, 832), (128, 416)];
    for (h, w) in sizes {
        let base = Tensor::<Flex, 4>::random([1, 16, h, w], Distribution::Uniform(-2.0, 2.0), &d)
            .into_data();
        let elu = best(reps, || {
            let x = Tensor::<Flex, 4>::from_data(base.clone(), &d);
            let t = Instant::now();
            let y = cbwloss::models::elu(x);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(y);
            ms
        });
        let sbase = Tensor::<Flex, 4>::random([1, 1, h, w], Distribution::Uniform(-4.0, 4.0), &d)
            .into_data();
        let sig = best(reps, || {
            let x = Tensor::<Flex, 4>::from_data(sbase.clone(), &d);
            let t = Instant::now();
            let y = burn::tensor::activation::sigmoid(x);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(y);
            ms
        });
        let pbase =
            Tensor::<Flex, 4>::random([1, 64, h / 2, w / 2], Distribution::Uniform(0.0, 1.0), &d)
                .into_data();
        let pool = best(reps, || {
            let x = Tensor::<Flex, 4>::from_data(pbase.clone(), &d);
            let t = Instant::now();
            let y = burn::tensor::module::max_pool2d(x, [3, 3], [2, 2], [1, 1], [1, 1], false);
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(y);
            ms
        });
        let pooli = best(reps, || {
            let x = Tensor::<Flex, 4>::from_data(pbase.clone(), &d);
            let t = Instant::now();
            let y = burn::tensor::module::max_pool2d_with_indices(
                x,
                [3, 3],
                [2, 2],
                [1, 1],
                [1, 1],
                false,
            );
            let ms = t.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(y);
            ms
        });
        println!("with indices {pooli:.2} ms");
        let x = Tensor::<Flex, 4>::from_data(pbase.clone(), &d);
        let a = burn::tensor::module::max_pool2d(x.clone(), [3, 3], [2, 2], [1, 1], [1, 1], false)
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        let b =
            burn::tensor::module::max_pool2d_with_indices(x, [3, 3], [2, 2], [1, 1], [1, 1], false)
                .0
                .into_data()
                .to_vec::<f32>()
                .unwrap();
        assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
        let _ = TensorData::new(vec![0f32], [1]);
        println!("{h}x{w}: elu [1,16,{h},{w}] {elu:.2} ms; sigmoid [1,1,{h},{w}] {sig:.2} ms; max_pool2d [1,64,{},{}] {pool:.2} ms", h / 2, w / 2);
    }
}
#[allow(dead_code)]
fn check() {}
