use burn::backend::{Autodiff, Flex};
fn main() { let d = burn::backend::flex::FlexDevice::default(); let t = burn::tensor::Tensor::<Autodiff<Flex>, 1>::from_floats([1.0, 2.0], &d); println!("{t}"); }
