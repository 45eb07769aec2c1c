//! Parameter inventory of a module: every tensor's path, shape and element count, as
//! `aranet inspect --arch NAME` prints it. Paths are Burn's (`fc1.weight`, `bn1.gamma`); they
//! equal PyTorch's state-dict keys except BN's `gamma`/`beta` (PyTorch `weight`/`bias`), which
//! burn-store's PyTorch adapter maps.

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// Whether a tensor is trained or is running state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensorKind {
    /// A trained parameter (counted in PyTorch's `parameters()`).
    Parameter,
    /// Running state such as BN's `running_mean`/`running_var` (a PyTorch buffer).
    Buffer,
}

/// One tensor of a module.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    /// Dotted path, e.g. `latentfeature.Convlayers1.0.conv1.weight`.
    pub path: String,
    /// Shape in Burn's layout (Linear weights are `[in, out]`, PyTorch's transposed).
    pub shape: Vec<usize>,
    /// Number of elements.
    pub count: usize,
    /// Parameter or buffer.
    pub kind: TensorKind,
}

/// All tensors of a module, in visiting order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Inventory {
    /// The tensors.
    pub tensors: Vec<TensorInfo>,
}

impl Inventory {
    /// Lists the tensors of `module` without materialising lazily initialised parameters.
    pub fn of<M: Module>(module: &M) -> Self {
        let mut visitor = Collector {
            path: Vec::new(),
            tensors: Vec::new(),
        };
        module.visit(&mut visitor);
        Self {
            tensors: visitor.tensors,
        }
    }

    /// Total trained parameters (what PyTorch's `sum(p.numel() for p in parameters())` gives).
    pub fn total_params(&self) -> usize {
        self.total(TensorKind::Parameter)
    }

    /// Total elements of running state.
    pub fn total_buffers(&self) -> usize {
        self.total(TensorKind::Buffer)
    }

    fn total(&self, kind: TensorKind) -> usize {
        self.tensors
            .iter()
            .filter(|t| t.kind == kind)
            .map(|t| t.count)
            .sum()
    }

    /// Trained parameters per layer (path without the tensor name), in visiting order.
    pub fn per_layer(&self) -> Vec<(String, usize)> {
        let mut layers: Vec<(String, usize)> = Vec::new();
        for t in self
            .tensors
            .iter()
            .filter(|t| t.kind == TensorKind::Parameter)
        {
            let layer = t.path.rsplit_once('.').map_or("", |(l, _)| l);
            match layers.last_mut() {
                Some((name, n)) if name == layer => *n += t.count,
                _ => layers.push((layer.to_string(), t.count)),
            }
        }
        layers
    }

    /// Trained parameters whose path starts with `prefix`.
    pub fn params_under(&self, prefix: &str) -> usize {
        self.tensors
            .iter()
            .filter(|t| t.kind == TensorKind::Parameter && t.path.starts_with(prefix))
            .map(|t| t.count)
            .sum()
    }
}

struct Collector {
    path: Vec<String>,
    tensors: Vec<TensorInfo>,
}

impl ModuleVisitor for Collector {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let shape = param.lazy_shape().to_vec();
        let leaf = self.path.last().map_or("", String::as_str);
        let kind = if leaf.starts_with("running_") {
            TensorKind::Buffer
        } else {
            TensorKind::Parameter
        };
        self.tensors.push(TensorInfo {
            path: self.path.join("."),
            count: shape.iter().product(),
            shape,
            kind,
        });
    }
}
