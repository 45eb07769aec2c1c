use burn::tensor::activation::relu;
use burn::tensor::{Device, Distribution, Tensor};
use std::time::Instant;

fn t<F: FnMut() -> Tensor<2>>(name: &str, mut f: F) {
    for _ in 0..2 {
        let _ = f().into_data();
    }
    let mut v = vec![];
    for _ in 0..7 {
        let s = Instant::now();
        let _ = f().into_data();
        v.push(s.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(f64::total_cmp);
    println!("{name}: {:.2} ms (min {:.2})", v[3], v[0]);
}
fn t3<F: FnMut() -> Tensor<3>>(name: &str, mut f: F) {
    for _ in 0..2 {
        let _ = f().into_data();
    }
    let mut v = vec![];
    for _ in 0..7 {
        let s = Instant::now();
        let _ = f().into_data();
        v.push(s.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(f64::total_cmp);
    println!("{name}: {:.2} ms (min {:.2})", v[3], v[0]);
}

fn main() {
    #[allow(deprecated)]
    let devs = [("flex", Device::flex()), ("ndarray", Device::ndarray())];
    for (dn, d) in devs {
        let x = Tensor::<2>::random([2048, 1024], Distribution::Default, &d);
        let y = x.clone().reshape([1, 2048, 1024]);
        t(&format!("{dn} max_dim(1) [1,2048,1024]"), || {
            y.clone().max_dim(1).reshape([1, 1024])
        });
        t(&format!("{dn} max_dim(0) [2048,1024]"), || {
            x.clone().max_dim(0)
        });
        t(&format!("{dn} swap+max_dim(2)"), || {
            y.clone().swap_dims(1, 2).max_dim(2).reshape([1, 1024])
        });
        t(&format!("{dn} host max"), || {
            let v = x.to_data().to_vec::<f32>().unwrap();
            let mut m = vec![f32::NEG_INFINITY; 1024];
            for row in v.chunks_exact(1024) {
                for (a, b) in m.iter_mut().zip(row) {
                    *a = a.max(*b);
                }
            }
            Tensor::<2>::from_data(burn::tensor::TensorData::new(m, [1, 1024]), &d)
        });
        let v = Tensor::<2>::random([1, 1024], Distribution::Default, &d);
        let big = Tensor::<2>::random([1024, 65536], Distribution::Default, &d);
        let big_t = Tensor::<2>::random([65536, 1024], Distribution::Default, &d);
        t(&format!("{dn} fc1_1 1x1024x65536"), || {
            v.clone().matmul(big.clone())
        });
        t(&format!("{dn} fc1_1 W[out,in] x v^T"), || {
            big_t
                .clone()
                .matmul(v.clone().reshape([1024, 1]))
                .reshape([1, 65536])
        });
        t(&format!("{dn} fc1_1 v x W[out,in]^T"), || {
            v.clone().matmul(big_t.clone().transpose())
        });
        t(&format!("{dn} host gemv [out,in]"), || {
            let w = big_t.to_data();
            let w = w.as_slice::<f32>().unwrap();
            let xv = v.to_data().to_vec::<f32>().unwrap();
            let out: Vec<f32> = w
                .chunks_exact(1024)
                .map(|r| r.iter().zip(&xv).map(|(a, b)| a * b).sum())
                .collect();
            Tensor::<2>::from_data(burn::tensor::TensorData::new(out, [1, 65536]), &d)
        });
    }
}
