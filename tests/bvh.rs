//! The GPU BVH builder on lavapipe: every structural invariant after each build, on ordinary
//! and degenerate inputs, with both builders (PLOC, the default, and the linear BVH), the
//! two-binding split, the quantized nodes traversal reads against their CPU twin, the radix sort against a CPU sort, and the trees' SAH costs against
//! a CPU binned-SAH build.

mod common;

use common::{Rng, binned_sah_build, gpu, random_soup};
use gpurad::bvh::{BuildOptions, BvhBuilder, BvhHost, BvhNode, Grid, LEAF_BIT, QNode, RadixSort};
use gpurad::gpu_scene::{GpuScene, flatten};
use gpurad::synth::room_with_spheres;

fn build_host(positions: &[f32], opts: BuildOptions) -> BvhHost {
    let g = gpu();
    let normals = vec![0.0f32; positions.len()];
    let ids = vec![0u32; positions.len() / 9];
    let gs = GpuScene::upload_raw(g, positions, &normals, &ids).unwrap();
    let bvh = BvhBuilder::new(g)
        .unwrap()
        .build(g, &gs.positions, gs.num_tris, &opts)
        .unwrap();
    let host = bvh.download(g).unwrap();
    check_quantized(&host, &bvh.download_quantized(g).unwrap());
    host
}

/// The nodes traversal reads (wgsl/bvh_quantize.wgsl) are exactly the CPU twin's
/// (`BvhHost::quantize`), and each child's grid box contains its float box and is at most
/// one grid step wider on each side.
fn check_quantized(host: &BvhHost, gpu_q: &(Grid, Vec<QNode>)) {
    let (grid, q) = host.quantize();
    assert_eq!(gpu_q.0, grid, "grid");
    assert_eq!(gpu_q.1, q, "quantized nodes");
    if host.tris.is_empty() {
        return;
    }
    for (n, qn) in host.nodes.iter().zip(&q) {
        for (child, lo, hi, w) in [
            (n.left, n.lmin, n.lmax, [qn.a[0], qn.a[1], qn.a[2]]),
            (n.right, n.rmin, n.rmax, [qn.b[0], qn.b[1], qn.b[2]]),
        ] {
            if child == gpurad::bvh::INVALID {
                continue;
            }
            let (qlo, qhi) = grid.dequantize(w);
            for a in 0..3 {
                let s = grid.step[a];
                assert!(
                    qlo[a] <= lo[a] && qhi[a] >= hi[a],
                    "grid box {qlo:?}..{qhi:?} does not contain {lo:?}..{hi:?}"
                );
                assert!(
                    lo[a] - qlo[a] <= s && qhi[a] - hi[a] <= s,
                    "grid box {qlo:?}..{qhi:?} is more than a step {s} wider than {lo:?}..{hi:?}"
                );
            }
        }
    }
}

/// Build with both builders, validate both; returns the default (PLOC) tree.
fn build_and_validate(name: &str, positions: &[f32]) -> BvhHost {
    let lbvh = build_host(positions, BuildOptions::lbvh());
    if let Err(e) = lbvh.validate(positions) {
        panic!("{name}: invalid LBVH: {e}");
    }
    let host = build_host(positions, BuildOptions::default_preset());
    match host.validate(positions) {
        Ok(s) => eprintln!(
            "{name}: {} triangles, depth {}, SAH {:.2} (LBVH {:.2})",
            s.leaves,
            s.depth,
            host.sah_cost(),
            lbvh.sah_cost()
        ),
        Err(e) => panic!("{name}: invalid PLOC BVH: {e}"),
    }
    host
}

#[test]
fn empty_one_and_two_triangles() {
    build_and_validate("empty", &[]);
    let one = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
    let h = build_and_validate("one", &one);
    assert_eq!(h.nodes.len(), 1);
    let mut two = one.to_vec();
    two.extend([5.0, 0.0, 0.0, 6.0, 0.0, 0.0, 5.0, 1.0, 0.0]);
    build_and_validate("two", &two);
}

#[test]
fn identical_triangles_give_a_balanced_tree() {
    // Every Morton code equal: the index tie-break alone shapes the tree (depth ~ log2 n).
    let tri = [1.0f32, 2.0, 3.0, 2.0, 2.0, 3.0, 1.0, 3.0, 3.0];
    let n = 5000;
    let positions: Vec<f32> = tri.iter().copied().cycle().take(9 * n).collect();
    for opts in [BuildOptions::default_preset(), BuildOptions::lbvh()] {
        let h = build_host(&positions, opts);
        let s = h.validate(&positions).unwrap();
        assert!(
            s.depth <= 15,
            "{opts:?}: depth {} for {n} identical triangles",
            s.depth
        );
    }
}

#[test]
fn a_chain_too_deep_for_the_traversal_stack_falls_back_to_the_linear_bvh() {
    // Nested triangles growing by 1.9x, all with a corner at the origin: the cheapest merge
    // is always the two smallest clusters, so greedy clustering makes a chain 99 levels
    // deep, past the traversal stack (64), merging one pair per iteration.
    let mut positions = Vec::new();
    for k in 0..100 {
        let s = 1.9f32.powi(k - 50);
        positions.extend([0.0, 0.0, 0.0, s, 0.0, 0.0, 0.0, s, 0.0]);
    }
    let lbvh = build_host(&positions, BuildOptions::lbvh());
    let h = build_host(&positions, BuildOptions::default_preset());
    let stats = h
        .validate(&positions)
        .expect("the fallback tree is valid and shallow enough");
    eprintln!("chain of 100: depth {}", stats.depth);
    assert_eq!(
        h.nodes, lbvh.nodes,
        "the deep PLOC tree was replaced by the linear BVH"
    );
}

#[test]
fn huge_tiny_and_flat_coordinates() {
    build_and_validate("huge (1e15)", &random_soup(2000, 1e15, -5e14, 1));
    build_and_validate("tiny (1e-15)", &random_soup(2000, 1e-15, 0.0, 2));
    build_and_validate("far from origin", &random_soup(2000, 1.0, 1e6, 3));
    // All in the plane z = 0: a flat axis must not divide by zero.
    let mut flat = random_soup(2000, 10.0, 0.0, 4);
    for (i, v) in flat.iter_mut().enumerate() {
        if i % 3 == 2 {
            *v = 0.0;
        }
    }
    build_and_validate("flat", &flat);
}

#[test]
fn random_soups_of_many_sizes() {
    for (i, n) in [3usize, 255, 256, 257, 1000, 65_537]
        .into_iter()
        .enumerate()
    {
        build_and_validate(
            &format!("soup {n}"),
            &random_soup(n, 100.0, -50.0, 10 + i as u64),
        );
    }
}

#[test]
fn room_scene_and_sah_against_cpu_binned_sah() {
    let room = room_with_spheres(10.0, 4, 24, 13);
    let positions = flatten(&room.positions);
    let ploc = build_and_validate("room", &positions);
    let lbvh = build_host(&positions, BuildOptions::lbvh());
    let cpu_tree = binned_sah_build(&positions);
    cpu_tree
        .validate(&positions)
        .expect("reference tree is valid");
    let (p, l, c) = (ploc.sah_cost(), lbvh.sah_cost(), cpu_tree.sah_cost());
    eprintln!(
        "SAH cost: GPU PLOC {p:.2} ({:.3}x), GPU LBVH {l:.2} ({:.3}x), CPU binned SAH {c:.2}",
        p / c,
        l / c
    );
    // PLOC (radius 8) was measured at 1.02x the binned-SAH cost here; 1.15x would mean the
    // clustering broke. A Morton-order LBVH costs much more on scenes like this one, where
    // a few wall triangles span the room and land deep in the tree: measured 1.86x.
    assert!(p >= c * 0.85 && p <= c * 1.15, "PLOC SAH {p} vs binned {c}");
    assert!(l >= c * 0.9 && l <= c * 2.2, "LBVH SAH {l} vs binned {c}");
}

#[test]
fn split_bindings_hold_the_same_tree() {
    let positions = random_soup(3000, 10.0, 0.0, 7);
    let whole = build_host(&positions, BuildOptions::default_preset());
    // 1000 nodes (64 B) / 1000 triangles (48 B) per binding: three bindings' worth would be
    // needed, two are there, so this must refuse; 1600 per binding splits in two.
    let g = gpu();
    let normals = vec![0.0f32; positions.len()];
    let gs = GpuScene::upload_raw(g, &positions, &normals, &vec![0; 3000]).unwrap();
    let err = BvhBuilder::new(g)
        .unwrap()
        .build(
            g,
            &gs.positions,
            gs.num_tris,
            &BuildOptions::default_preset().with_binding_cap(64 * 1000),
        )
        .err()
        .expect("a tree needing three bindings must be refused");
    assert!(err.to_string().contains("MiB"), "{err}");
    let split = build_host(
        &positions,
        BuildOptions::default_preset().with_binding_cap(64 * 1600),
    );
    split.validate(&positions).unwrap();
    assert_eq!(whole.nodes, split.nodes);
    assert_eq!(whole.tris, split.tris);
    // Traversal of the split tree (the BVH_SPLIT variant) finds the very same hits.
    let builder = BvhBuilder::new(g).unwrap();
    let opts = BuildOptions::default_preset();
    let t_whole = builder.build(g, &gs.positions, gs.num_tris, &opts).unwrap();
    let t_split = builder
        .build(
            g,
            &gs.positions,
            gs.num_tris,
            &opts.with_binding_cap(64 * 1600),
        )
        .unwrap();
    let i = t_split.info;
    assert!(i.node_split < i.num_nodes && i.tri_split < i.num_tris);
    assert_eq!(
        t_whole.download_quantized(g).unwrap(),
        t_split.download_quantized(g).unwrap(),
        "the quantized nodes split at the same index"
    );
    let mut r = Rng(5);
    let rays: Vec<gpurad::trace::Ray> = (0..4000)
        .map(|_| gpurad::trace::Ray {
            origin: [0, 1, 2].map(|_| r.range(-2.0, 12.0) as f32),
            tmin: 0.0,
            dir: r.dir().map(|x| x as f32),
            tmax: f32::MAX,
        })
        .collect();
    let caster = gpurad::trace::RayCaster::new(g).unwrap();
    let a = caster.closest(g, &t_whole, &rays).unwrap();
    let b = caster.closest(g, &t_split, &rays).unwrap();
    assert!(a.iter().filter(|h| h.tri != gpurad::trace::MISS).count() > 100);
    assert_eq!(a, b, "split and whole trees traverse alike");
    // Four rays a walk, over the split tree too (its BVH_SPLIT variant): the same hits as the
    // single-ray walk, up to rounding (which the GL path does otherwise for the
    // hand-vectorised arithmetic) and ties, and split and whole alike exactly.
    let four = gpurad::trace::Walk::Four;
    let (fa, fb) = (
        caster.closest_by(g, &t_whole, &rays, four).unwrap(),
        caster.closest_by(g, &t_split, &rays, four).unwrap(),
    );
    assert_eq!(fa, fb, "four a walk: split and whole trees traverse alike");
    for (i, (x, y)) in fa.iter().zip(&a).enumerate() {
        let rel = (x.t as f64 - y.t as f64).abs() / (y.t as f64).abs().max(1e-30);
        assert!(
            (x.tri == gpurad::trace::MISS) == (y.tri == gpurad::trace::MISS) && rel <= 1e-5,
            "ray {i}: four a walk {x:?}, one a walk {y:?}"
        );
    }
    assert_eq!(
        caster.any(g, &t_whole, &rays).unwrap(),
        caster.any(g, &t_split, &rays).unwrap()
    );
}

#[test]
fn radix_sort_matches_a_stable_cpu_sort() {
    let g = gpu();
    let sort = RadixSort::new(g).unwrap();
    for (n, bits) in [
        (1usize, 32u32),
        (17, 32),
        (256, 8),
        (4097, 30),
        (100_000, 32),
    ] {
        let mut r = Rng(n as u64);
        // Few distinct keys for small n so stability is exercised.
        let mask = if bits == 32 {
            u32::MAX
        } else {
            (1u32 << bits) - 1
        };
        let keys: Vec<u32> = (0..n)
            .map(|_| (r.next_u64() as u32) & mask & if n < 5000 { 0xF0F } else { !0 })
            .collect();
        let values: Vec<u32> = (0..n as u32).collect();
        let kb = g.storage_init("k", &keys).unwrap();
        let vb = g.storage_init("v", &values).unwrap();
        let tk = g.storage("tk", n as u64 * 4).unwrap();
        let tv = g.storage("tv", n as u64 * 4).unwrap();
        // The larger sorts with the smallest submission caps too: a submission per digit.
        let tiny = g.with_submission_caps(gpurad::gpu::submit::SubmissionCaps::tiny());
        let g = if n > 4000 { &tiny } else { g };
        let mut enc = g.encoder("radix sort test");
        sort.encode(g, &mut enc, None, &kb, &vb, &tk, &tv, n as u32, bits)
            .unwrap();
        g.submit(enc);
        let got_k: Vec<u32> = g.read(&kb, n).unwrap();
        let got_v: Vec<u32> = g.read(&vb, n).unwrap();
        let mut expect: Vec<(u32, u32)> = keys.iter().copied().zip(values).collect();
        expect.sort_by_key(|p| p.0); // stable
        assert_eq!(
            got_k,
            expect.iter().map(|p| p.0).collect::<Vec<_>>(),
            "keys, n = {n}"
        );
        assert_eq!(
            got_v,
            expect.iter().map(|p| p.1).collect::<Vec<_>>(),
            "values (stability), n = {n}"
        );
    }
}

#[test]
fn traversal_speed_follows_sah_cost() {
    // Not a timed assertion: prints how much a better tree (CPU binned SAH, uploaded) speeds
    // up the same WGSL traversal over the GPU LBVH, as a ratio within one run.
    let g = gpu();
    let room = room_with_spheres(20.0, 4, 48, 25);
    let positions = flatten(&room.positions);
    let normals = flatten(&room.normals);
    let gs = GpuScene::upload_raw(g, &positions, &normals, &room.material_ids).unwrap();
    let builder = BvhBuilder::new(g).unwrap();
    let lbvh = builder
        .build(g, &gs.positions, gs.num_tris, &BuildOptions::lbvh())
        .unwrap();
    let ploc = builder
        .build(
            g,
            &gs.positions,
            gs.num_tris,
            &BuildOptions::default_preset(),
        )
        .unwrap();
    let sah_host = binned_sah_build(&positions);
    let sah = gpurad::bvh::Bvh::upload(g, &sah_host).unwrap();
    let caster = gpurad::trace::RayCaster::new(g).unwrap();
    let count = 200_000u32;
    let rb = g.storage("rays", count as u64 * 32).unwrap();
    let hb = g.storage("hits", count as u64 * 16).unwrap();
    let mut enc = g.device.create_command_encoder(&Default::default());
    gpurad::trace::RayGen::new(g)
        .unwrap()
        .encode_incoherent(g, &mut enc, &gs, &rb, count, 3)
        .unwrap();
    g.queue.submit([enc.finish()]);
    let time = |bvh: &gpurad::bvh::Bvh| {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = std::time::Instant::now();
            let mut enc = g.device.create_command_encoder(&Default::default());
            caster
                .encode_closest(g, &mut enc, bvh, &rb, &hb, count as u64)
                .unwrap();
            g.queue.submit([enc.finish()]);
            g.wait().unwrap();
            best = best.min(t.elapsed().as_secs_f64());
        }
        best
    };
    let (tl, tp, ts) = (time(&lbvh), time(&ploc), time(&sah));
    // Traversal cost per ray from the CPU twin, over the same rays.
    let rays: Vec<gpurad::trace::Ray> = g.read(&rb, 2000).unwrap();
    for (name, host) in [
        ("LBVH", lbvh.download(g).unwrap()),
        ("PLOC", ploc.download(g).unwrap()),
        ("binned SAH", sah_host.clone()),
    ] {
        let (mut v, mut t) = (0u64, 0u64);
        for r in &rays {
            let (_, visits, tests) = common::traverse_counting(
                &host,
                r.origin.map(|x| x as f64),
                r.dir.map(|x| x as f64),
            );
            v += visits as u64;
            t += tests as u64;
        }
        eprintln!(
            "{name}: {:.1} node visits, {:.1} triangle tests per incoherent ray",
            v as f64 / 2000.0,
            t as f64 / 2000.0
        );
    }
    let mr = |t: f64| count as f64 / t / 1e6;
    eprintln!(
        "{} tris, incoherent rays: LBVH (SAH {:.1}) {:.2} Mrays/s; PLOC (SAH {:.1}) {:.2}; \
         CPU binned SAH (SAH {:.1}) {:.2}; PLOC/LBVH speed-up {:.2}x",
        gs.num_tris,
        lbvh.download(g).unwrap().sah_cost(),
        mr(tl),
        ploc.download(g).unwrap().sah_cost(),
        mr(tp),
        sah_host.sah_cost(),
        mr(ts),
        tl / tp
    );
}

#[test]
fn the_smallest_submission_caps_build_the_same_tree() {
    // With `bvh_items` below the cluster count, each PLOC iteration runs in ranges of whole
    // scan blocks (4,096 clusters), a submission per range and pass, and the quantize pass
    // in ranges of 64 nodes (src/bvh/ploc.rs, src/bvh/build.rs): the tree, its leaves and
    // its quantized nodes are the same as from the default caps, bit for bit.
    let g = gpu();
    let positions = random_soup(20_000, 100.0, -50.0, 77);
    let normals = vec![0.0f32; positions.len()];
    let ids = vec![0u32; positions.len() / 9];
    let gs = GpuScene::upload_raw(g, &positions, &normals, &ids).unwrap();
    let tiny = g.with_submission_caps(gpurad::gpu::submit::SubmissionCaps::tiny());
    let some = g.with_submission_caps(gpurad::gpu::submit::SubmissionCaps {
        bvh_items: 9_000,
        ..Default::default()
    });
    let mut trees = Vec::new();
    for gpu in [g, &tiny, &some] {
        let bvh = BvhBuilder::new(gpu)
            .unwrap()
            .build(
                gpu,
                &gs.positions,
                gs.num_tris,
                &BuildOptions::default_preset(),
            )
            .unwrap();
        let host = bvh.download(gpu).unwrap();
        host.validate(&positions).unwrap();
        trees.push((host, bvh.download_quantized(gpu).unwrap()));
    }
    for (k, (host, q)) in trees.iter().enumerate().skip(1) {
        assert_eq!(host.nodes, trees[0].0.nodes, "caps {k}: nodes");
        assert_eq!(host.tris, trees[0].0.tris, "caps {k}: leaves");
        assert_eq!(q, &trees[0].1, "caps {k}: quantized nodes");
    }
}

/// The CPU twin of wgsl/bvh_ploc.wgsl (Meister and Bittner's PLOC as the shader runs it):
/// from one cluster per leaf in the GPU tree's leaf order (the Morton order its radix sort
/// made, which `radix_sort_matches_a_stable_cpu_sort` checks), each iteration every cluster
/// picks, within `radius` positions either side, the partner of least merged half-area
/// (ties: the nearer, then the pair at an even position, then the lower), mutual pairs
/// merge into the left one's slot in slot order, and node numbers count down from n - 2 in
/// merge order. Returns the nodes and the iterations.
fn cpu_ploc(
    positions: &[f32],
    tris: &[gpurad::bvh::TriAccel],
    radius: usize,
) -> (Vec<BvhNode>, u32) {
    type Cluster = ([f32; 3], [f32; 3], u32);
    let min3 = |a: [f32; 3], b: [f32; 3]| std::array::from_fn(|k| a[k].min(b[k]));
    let max3 = |a: [f32; 3], b: [f32; 3]| std::array::from_fn(|k| a[k].max(b[k]));
    let half_area = |lo: [f32; 3], hi: [f32; 3]| {
        let d: [f32; 3] = std::array::from_fn(|k| (hi[k] - lo[k]).max(0.0));
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    };
    let n = tris.len();
    let mut clusters: Vec<Cluster> = tris
        .iter()
        .enumerate()
        .map(|(j, t)| {
            let v = |c: usize| -> [f32; 3] {
                std::array::from_fn(|k| positions[t.id as usize * 9 + c * 3 + k])
            };
            (
                min3(v(0), min3(v(1), v(2))),
                max3(v(0), max3(v(1), v(2))),
                LEAF_BIT | j as u32,
            )
        })
        .collect();
    let mut nodes = vec![BvhNode::EMPTY; n - 1];
    let (mut merged, mut iterations) = (0u32, 0u32);
    while clusters.len() > 1 {
        iterations += 1;
        let count = clusters.len();
        let nn: Vec<usize> = (0..count)
            .map(|i| {
                let mut best = (f32::MAX, (u32::MAX, u32::MAX, u32::MAX), usize::MAX);
                for j in i.saturating_sub(radius)..=(count - 1).min(i + radius) {
                    if j == i {
                        continue;
                    }
                    let a = half_area(
                        min3(clusters[i].0, clusters[j].0),
                        max3(clusters[i].1, clusters[j].1),
                    );
                    let low = i.min(j) as u32;
                    let rank = (i.max(j) as u32 - low, low & 1, low);
                    if a < best.0 || (a == best.0 && rank < best.1) {
                        best = (a, rank, j);
                    }
                }
                best.2
            })
            .collect();
        let mut next = Vec::with_capacity(count);
        let mut made = 0u32;
        for (i, &j) in nn.iter().enumerate() {
            let mutual = nn[j] == i;
            if mutual && i > j {
                continue;
            }
            if !mutual {
                next.push(clusters[i]);
                continue;
            }
            let (c, o) = (clusters[i], clusters[j]);
            let node = n as u32 - 2 - (merged + made);
            made += 1;
            nodes[node as usize] = BvhNode {
                lmin: c.0,
                left: c.2,
                lmax: c.1,
                right: o.2,
                rmin: o.0,
                rmax: o.1,
                ..BvhNode::EMPTY
            };
            next.push((min3(c.0, o.0), max3(c.1, o.1), node));
        }
        merged += made;
        clusters = next;
    }
    (nodes, iterations)
}

#[test]
fn ploc_is_its_cpu_twin_node_for_node() {
    // Sizes on both sides of the clusters wgsl/bvh_ploc.wgsl `tail_main` finishes in one
    // workgroup (256): a tree of up to 256 triangles is made there alone, a larger one by
    // the iteration passes down to about 256 clusters and the tail from there (a tail that
    // read its clusters before they were all loaded picked other partners from 16
    // triangles on). Ties: identical triangles, every area equal. Not a tessellated scene:
    // the twin rounds each product of the half-area apart, while llvmpipe fuses some into
    // multiply-adds, so where candidates' areas tie to the last bit (the synthetic room's
    // walls and spheres) the two may pick other partners (14 to 271 of its 587 nodes
    // differed, by the order the twin fused in; the multi-pass build before the tail
    // differed as much). `the_smallest_submission_caps_build_the_same_tree` checks that
    // trees the tail finishes at other cluster counts are the same, bit for bit.
    let tri = [1.0f32, 2.0, 3.0, 2.0, 2.0, 3.0, 1.0, 3.0, 3.0];
    let mut cases: Vec<(String, Vec<f32>)> = [2usize, 3, 16, 100, 255, 256, 257, 1000, 5000]
        .into_iter()
        .map(|n| {
            (
                format!("soup {n}"),
                random_soup(n, 100.0, -50.0, 40 + n as u64),
            )
        })
        .collect();
    cases.push((
        "identical 300".into(),
        tri.iter().copied().cycle().take(9 * 300).collect(),
    ));
    // And nodes split across two bindings below 256 (the tail writes the second binding
    // too): 250 triangles whose first binding holds 130 nodes, 1,000 whose first holds 600.
    let mut runs: Vec<(String, Vec<f32>, BuildOptions)> = cases
        .into_iter()
        .map(|(name, p)| (name, p, BuildOptions::default_preset()))
        .collect();
    for (n, nodes) in [(250usize, 130u64), (1000, 600)] {
        runs.push((
            format!("soup {n}, {nodes} nodes a binding"),
            random_soup(n, 100.0, -50.0, 90 + n as u64),
            BuildOptions::default_preset().with_binding_cap(64 * nodes),
        ));
    }
    for (name, positions, opts) in runs {
        let host = build_host(&positions, opts);
        host.validate(&positions).unwrap();
        let (twin, iterations) = cpu_ploc(&positions, &host.tris, 8);
        let differ = host.nodes.iter().zip(&twin).filter(|(a, b)| a != b).count();
        eprintln!(
            "{name}: {} nodes, {iterations} iterations, {differ} differ",
            twin.len()
        );
        assert_eq!(
            differ,
            0,
            "{name}: {differ} of {} nodes differ from the CPU twin",
            twin.len()
        );
    }
}
