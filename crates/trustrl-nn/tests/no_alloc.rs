//! After warm-up, a training update (forward, backward, Adam) and inference allocate nothing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use trustrl_nn::{clip_grad_norm, Activation, Adam, Mlp};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn updates_and_inference_do_not_allocate() {
    for (sizes, acts, batch) in [
        (vec![4, 64, 64, 2], vec![Activation::Tanh, Activation::Tanh, Activation::Identity], 64),
        (vec![4, 256, 256, 1], vec![Activation::Relu, Activation::Relu, Activation::Identity], 256),
    ] {
        let mut net = Mlp::<f32>::new(&sizes, &acts).unwrap();
        let mut ws = net.workspace(batch);
        let mut act_ws = net.workspace(1);
        let mut grads = vec![0.0f32; net.num_params()];
        let mut dx = vec![0.0f32; batch * sizes[0]];
        let mut adam = Adam::new(net.num_params(), 1e-3);
        let x = vec![0.1f32; batch * sizes[0]];
        let dy = vec![0.01f32; batch * net.output_dim()];
        let mut step = |net: &mut Mlp<f32>| {
            net.forward(&mut ws, &x).unwrap();
            net.backward(&mut ws, &dy, Some(&mut grads), Some(&mut dx)).unwrap();
            clip_grad_norm(&mut grads, 0.5);
            adam.step(&mut net.params, &grads);
            net.forward(&mut act_ws, &x[..sizes[0]]).unwrap();
        };
        step(&mut net); // warm-up (GEMM kernels may set up thread-local state)
        let before = ALLOCS.load(Ordering::SeqCst);
        for _ in 0..20 {
            step(&mut net);
        }
        assert_eq!(ALLOCS.load(Ordering::SeqCst) - before, 0, "{sizes:?}: allocations during updates");
    }
}
