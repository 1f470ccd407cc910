pub fn x() -> tch::Tensor { tch::Tensor::zeros([1], (tch::Kind::Float, tch::Device::Cpu)) }
