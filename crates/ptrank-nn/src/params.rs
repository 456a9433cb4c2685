//! Seeded construction and named parameter arrays.
//!
//! burn draws initial weights from one process-wide generator, lazily, at a parameter's first
//! use. [`seeded`] makes construction reproducible: under a lock it seeds that generator, builds
//! the net and draws every parameter in a fixed order, so the same seed gives the same weights
//! even when other threads build nets at the same time. No other ptrank code draws from burn's
//! generator (VAE noise and batch order come from our own seeded streams).
//!
//! [`export`] and [`import`] move parameters (and running statistics) in and out of a net as
//! named f32 arrays with checkpoint keys such as `encoder.convs.0.weight`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Mutex;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use ptrank_core::{Error, Result};

static INIT_LOCK: Mutex<()> = Mutex::new(());

struct Materialize;

impl ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Builds a net with burn's generator seeded by `seed` and every weight drawn before returning.
pub fn seeded<M: Module>(seed: u64, device: &Device, build: impl FnOnce(&Device) -> M) -> M {
    let _guard = INIT_LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    device.seed(seed);
    let net = build(device);
    net.visit(&mut Materialize);
    net
}

/// One named parameter array.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedArray {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub values: Vec<f32>,
}

#[derive(Default)]
struct Collect {
    path: Vec<String>,
    out: BTreeMap<String, NamedArray>,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let t = param.transform_for_save().val();
        let shape = t.dims().to_vec();
        // A float parameter always reads back as f32 on the backends we build; an empty array
        // here would be refused by `import` (shape mismatch), never loaded silently.
        let values = t.try_into_vec_as::<f32>().unwrap_or_default();
        self.out.insert(self.path.join("."), NamedArray { shape, values });
    }
}

/// Every parameter and running statistic of `net`, by checkpoint key.
pub fn export<M: Module>(net: &M) -> BTreeMap<String, NamedArray> {
    // `valid` merges pending running-statistic updates before they are read.
    let net = net.valid();
    let mut c = Collect::default();
    net.visit(&mut c);
    c.out
}

struct Load<'a> {
    path: Vec<String>,
    arrays: BTreeMap<String, NamedArray>,
    problems: Vec<String>,
    source: &'a Path,
}

impl ModuleMapper for Load<'_> {
    fn enter_module(&mut self, name: &str, _container: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let key = self.path.join(".");
        let Some(a) = self.arrays.remove(&key) else {
            self.problems.push(format!("array `{key}` is missing"));
            return param;
        };
        let want = param.lazy_shape().dims::<D>().to_vec();
        if a.shape != want {
            self.problems.push(format!("array `{key}` has shape {:?}, the net expects {want:?}", a.shape));
            return param;
        }
        if a.values.iter().any(|v| !v.is_finite()) {
            self.problems.push(format!("array `{key}` holds a non-finite value"));
            return param;
        }
        let device = param.lazy_device();
        let tensor = Tensor::<D>::from_data(TensorData::new(a.values, a.shape), &device);
        let id = param.id;
        param.transform_for_load(tensor, id)
    }
}

/// Loads named arrays into `net` (built with the right shape); `source` names the file in errors.
/// Missing, extra, misshapen or non-finite arrays are refused.
pub fn import<M: Module>(net: M, arrays: BTreeMap<String, NamedArray>, source: &Path) -> Result<M> {
    let mut load = Load { path: Vec::new(), arrays, problems: Vec::new(), source };
    let net = net.map(&mut load);
    if let Some(extra) = load.arrays.keys().next() {
        load.problems.push(format!("array `{extra}` does not belong to this net"));
    }
    match load.problems.first() {
        Some(p) => Err(Error::format(load.source, p.clone())),
        None => Ok(net),
    }
}
