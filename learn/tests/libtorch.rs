//! libtorch is wired in: a small network runs forward and backward, and autograd's gradient
//! agrees with a central finite difference.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

#[test]
fn autograd_matches_finite_difference() {
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let root = vs.root();
    let net = nn::seq()
        .add(nn::linear(&root / "l1", 4, 8, Default::default()))
        .add_fn(|x| x.tanh())
        .add(nn::linear(&root / "l2", 8, 1, Default::default()));
    let mut vs = vs;
    vs.double();
    let x = Tensor::randn([5, 4], (Kind::Double, Device::Cpu));
    let loss = |net: &nn::Sequential| net.forward(&x).pow_tensor_scalar(2).mean(Kind::Double);

    let l = loss(&net);
    l.backward();
    let w = vs
        .variables()
        .into_iter()
        .find(|(name, _)| name == "l1.weight")
        .map(|(_, t)| t)
        .expect("l1.weight");
    let analytic = w.grad().double_value(&[2, 1]);
    assert!(
        analytic.abs() > 1e-6,
        "gradient should not vanish: {analytic}"
    );

    let eps = 1e-6;
    let bumped = |delta: f64| {
        tch::no_grad(|| {
            let _ = w.get(2).get(1).f_add_(&Tensor::from(delta)).unwrap();
        });
        let v = tch::no_grad(|| loss(&net).double_value(&[]));
        tch::no_grad(|| {
            let _ = w.get(2).get(1).f_sub_(&Tensor::from(delta)).unwrap();
        });
        v
    };
    let numeric = (bumped(eps) - bumped(-eps)) / (2.0 * eps);
    let rel = (analytic - numeric).abs() / analytic.abs().max(1e-12);
    assert!(
        rel < 1e-6,
        "analytic {analytic} vs numeric {numeric} (rel {rel})"
    );
}

#[test]
fn device_choice_resolves() {
    use fowm_learn::DeviceChoice;
    assert_eq!(
        "cpu".parse::<DeviceChoice>().unwrap().resolve().unwrap(),
        Device::Cpu
    );
    let auto = DeviceChoice::Auto.resolve().unwrap();
    assert_eq!(auto == Device::Cpu, !tch::Cuda::is_available());
    if !tch::Cuda::is_available() {
        assert!(DeviceChoice::Cuda.resolve().is_err());
    }
    assert!("tpu".parse::<DeviceChoice>().is_err());
}

#[test]
fn cuda_backend_is_linked_when_libtorch_has_one() {
    // The default --as-needed link drops libtorch_cuda; the build script keeps it.
    let report = fowm_learn::DeviceReport::probe();
    assert_eq!(
        report.cuda_backend,
        fowm_learn::device::libtorch_has_cuda_backend(),
        "{report:?}"
    );
}

#[test]
fn the_loaded_libtorch_is_the_one_linked_and_its_version_is_read() {
    // `fowm learn devices` and the benchmark's same-torch check rely on this.
    let loaded = fowm_learn::device::loaded_libtorch().expect("libtorch_cpu.so mapped");
    let linked = std::fs::canonicalize(env!("FOWM_LIBTORCH_LIB")).unwrap();
    assert_eq!(std::fs::canonicalize(&loaded.lib).unwrap(), linked);
    assert!(
        loaded.version.starts_with("2.13.0"),
        "tch 0.26 builds against libtorch 2.13.0, read {:?}",
        loaded.version
    );
}
