// The gather estimator's parameters (wgsl/gather.wgsl, wgsl/gather_emission.wgsl).
// Keep in sync with src/solve/transfer.rs `GatherParams`.
// One chunk of receivers: first_receiver .. first_receiver + receivers; slot q of the
// chunk is ray q % M of receiver first_receiver + q / M.
struct GatherParams {
    receivers: u32,
    rays_per_receiver: u32,
    seed: u32,
    first_receiver: u32,
}
