//! Prints the largest |value| of every parameter of a run's newest checkpoint (development aid
//! for diagnosing divergence). Args: RUN_DIR.
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;
type B = cbwloss::CpuBackend;
struct Show(Vec<String>);
impl ModuleVisitor<B> for Show {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.0.push(name.into());
    }
    fn exit_module(&mut self, _: &str, _: &str) {
        self.0.pop();
    }
    fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<B, D>>) {
        let t = p.val();
        let m = cbwloss::host_values(t.clone().abs().max()).unwrap()[0];
        let mean = cbwloss::host_values(t.abs().mean()).unwrap()[0];
        println!(
            "{:<40} max {:>10.4} mean {:>10.5}",
            self.0.join("."),
            m,
            mean
        );
    }
}
pub fn main() {
    let run = crate::args().nth(1).expect("RUN_DIR");
    let d = Default::default();
    let (_c, model) =
        cbwloss::train::checkpoint::load_run::<B>(std::path::Path::new(&run), &d).unwrap();
    model.visit(&mut Show(Vec::new()));
}
