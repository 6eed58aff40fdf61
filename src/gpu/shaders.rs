//! WGSL sources: the files in `wgsl/`, a tiny include step, naga validation with spans, and
//! the binding list of each stage derived from naga's reflection (one source of truth: the
//! Rust side never types a stage's bindings by hand).
//!
//! A stage file is a top-level `wgsl/*.wgsl`; shared structs and functions live in
//! `wgsl/shared/` and are pulled in by a line `#include "shared/NAME.wgsl"` (each file once,
//! recursively). The sources are compiled into the binary with `include_str!` from `wgsl/`,
//! so a release binary does not depend on the working directory.

use crate::{Error, Result};

/// One WGSL file of `wgsl/`, by its path relative to that folder.
pub struct ShaderFile {
    pub path: &'static str,
    pub source: &'static str,
}

macro_rules! wgsl_files {
    ($($path:literal),* $(,)?) => {
        &[$(ShaderFile {
            path: $path,
            source: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/wgsl/", $path)),
        }),*]
    };
}

/// Every file of `wgsl/` (a test checks this list against the folder).
pub const FILES: &[ShaderFile] = wgsl_files![
    "shared/dispatch.wgsl",
    "shared/bvh_types.wgsl",
    "shared/ray.wgsl",
    "shared/bvh_walk.wgsl",
    "shared/grid_types.wgsl",
    "shared/support_grid.wgsl",
    "shared/fill_params.wgsl",
    "shared/traverse.wgsl",
    "shared/traverse4.wgsl",
    "shared/batch4.wgsl",
    "shared/row_place.wgsl",
    "shared/rng.wgsl",
    "shared/bvh_build.wgsl",
    "shared/ploc_types.wgsl",
    "shared/triangles.wgsl",
    "shared/store_node.wgsl",
    "shared/material.wgsl",
    "shared/site.wgsl",
    "shared/site_face.wgsl",
    "shared/boxes.wgsl",
    "shared/lights.wgsl",
    "shared/basis.wgsl",
    "shared/changes.wgsl",
    "shared/cdf.wgsl",
    "shared/gather_params.wgsl",
    "shared/surface.wgsl",
    "shared/image.wgsl",
    "shared/color.wgsl",
    "shared/environment.wgsl",
    "shared/environment_sampling.wgsl",
    "shared/tile_span.wgsl",
    "bvh_bounds.wgsl",
    "bvh_morton.wgsl",
    "radix_sort.wgsl",
    "bvh_hierarchy.wgsl",
    "bvh_refit.wgsl",
    "bvh_pack.wgsl",
    "bvh_quantize.wgsl",
    "bvh_ploc.wgsl",
    "bvh_ploc_state.wgsl",
    "trace_closest.wgsl",
    "trace_any.wgsl",
    "hit_surface.wgsl",
    "ray_gen.wgsl",
    "scan_f32.wgsl",
    "centroids.wgsl",
    "ungroup_sites.wgsl",
    "site_points.wgsl",
    "radii.wgsl",
    "fill_gaps.wgsl",
    "occlusion_radius.wgsl",
    "order_sites.wgsl",
    "emission.wgsl",
    "support_boxes.wgsl",
    "basis_eval.wgsl",
    "transfer_pairwise.wgsl",
    "transfer_near.wgsl",
    "jacobi.wgsl",
    "render_basis.wgsl",
    "gather.wgsl",
    "gather_emission.wgsl",
    "combine_light.wgsl",
    "jacobi_sparse.wgsl",
    "jacobi_gate.wgsl",
    "compact_rows.wgsl",
    "repack_rows.wgsl",
    "hit_sites.wgsl",
    "emission_sample.wgsl",
    "emitter_tiles.wgsl",
    "element_values.wgsl",
    "poisson.wgsl",
    "element_sums.wgsl",
    "scale_rows.wgsl",
    "emitter_power.wgsl",
    "nee.wgsl",
    "compact_sites.wgsl",
    "site_emission.wgsl",
    "compose.wgsl",
    "probe.wgsl",
    "site_distance.wgsl",
    "background.wgsl",
    "environment_weights.wgsl",
    "environment_sample.wgsl",
    "support_grid.wgsl",
    "coverage_check.wgsl",
];

/// The stage files (top level of `wgsl/`), each a complete shader after includes.
pub fn stages() -> impl Iterator<Item = &'static ShaderFile> {
    FILES.iter().filter(|f| !f.path.starts_with("shared/"))
}

fn file(path: &str) -> Option<&'static ShaderFile> {
    FILES.iter().find(|f| f.path == path)
}

/// [`compose`], then each `override NAME: TYPE = DEFAULT;` named in `consts` becomes
/// `const NAME: TYPE = VALUE;`, so the compiler folds it before the driver sees the shader
/// (a variant without the branches it never takes; pipeline constants were measured not to
/// be folded by lavapipe). An unknown name is an error.
pub fn compose_with(name: &str, consts: &[(&str, &str)]) -> Result<String> {
    let mut out = compose(name)?;
    for (cname, value) in consts {
        let prefix = format!("override {cname}:");
        let line = out
            .lines()
            .find(|l| l.trim_start().starts_with(&prefix))
            .ok_or_else(|| Error::Shader {
                name: name.into(),
                message: format!("no `override {cname}` to set"),
            })?
            .to_string();
        let ty = line
            .trim_start()
            .trim_start_matches(&prefix)
            .split('=')
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        out = out.replace(&line, &format!("const {cname}: {ty} = {value};"));
    }
    Ok(out)
}

/// The stage `name` with its includes expanded. Each included file is marked by a comment
/// line so naga's spans in the composed text can be traced back to the file.
pub fn compose(name: &str) -> Result<String> {
    let root = file(name).ok_or_else(|| Error::Shader {
        name: name.into(),
        message: "no such file in wgsl/".into(),
    })?;
    let mut out = String::new();
    let mut seen = Vec::new();
    expand(root, &mut out, &mut seen)?;
    Ok(out)
}

fn expand(f: &'static ShaderFile, out: &mut String, seen: &mut Vec<&'static str>) -> Result<()> {
    if seen.contains(&f.path) {
        return Ok(());
    }
    seen.push(f.path);
    out.push_str(&format!("// ---- begin {} ----\n", f.path));
    for (lineno, line) in f.source.lines().enumerate() {
        if let Some(rest) = line.trim_start().strip_prefix("#include") {
            let target = rest.trim().trim_matches('"');
            let inc = file(target).ok_or_else(|| Error::Shader {
                name: f.path.into(),
                message: format!("line {}: #include of unknown file {target:?}", lineno + 1),
            })?;
            expand(inc, out, seen)?;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out.push_str(&format!("// ---- end {} ----\n", f.path));
    Ok(())
}

/// Parse and validate a composed stage with naga. Errors carry naga's annotated source span.
pub fn validate(name: &str) -> Result<naga::Module> {
    validate_source(name, &compose(name)?)
}

/// Parse and validate WGSL text; `name` is used in the error's spans.
pub fn validate_source(name: &str, source: &str) -> Result<naga::Module> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| Error::Shader {
        name: name.into(),
        message: e.emit_to_string_with_path(source, name),
    })?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| Error::Shader {
        name: name.into(),
        message: e.emit_to_string_with_path(source, name),
    })?;
    Ok(module)
}

/// How a stage binds one resource (group 0).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BindingDecl {
    pub binding: u32,
    pub name: String,
    pub kind: BindingKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    StorageRead,
    StorageReadWrite,
    Uniform,
}

/// The bindings a stage declares, in binding order, read off naga's module.
pub fn reflect_bindings(name: &str, module: &naga::Module) -> Result<Vec<BindingDecl>> {
    let mut out = Vec::new();
    for (_, var) in module.global_variables.iter() {
        let Some(rb) = &var.binding else { continue };
        if rb.group != 0 {
            return Err(Error::Shader {
                name: name.into(),
                message: format!("binding group {} used; gpurad stages use group 0", rb.group),
            });
        }
        let kind = match var.space {
            naga::AddressSpace::Storage { access } => {
                if access.contains(naga::StorageAccess::STORE) {
                    BindingKind::StorageReadWrite
                } else {
                    BindingKind::StorageRead
                }
            }
            naga::AddressSpace::Uniform => BindingKind::Uniform,
            other => {
                return Err(Error::Shader {
                    name: name.into(),
                    message: format!("binding {} in unsupported space {other:?}", rb.binding),
                });
            }
        };
        out.push(BindingDecl {
            binding: rb.binding,
            name: var.name.clone().unwrap_or_default(),
            kind,
        });
    }
    out.sort_by_key(|b| b.binding);
    for (i, b) in out.iter().enumerate() {
        if b.binding as usize != i {
            return Err(Error::Shader {
                name: name.into(),
                message: format!(
                    "bindings must be dense from 0; found {} at position {i}",
                    b.binding
                ),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_stage_validates_with_naga() {
        let mut failures = Vec::new();
        for f in stages() {
            match validate(f.path).and_then(|m| reflect_bindings(f.path, &m).map(|_| m)) {
                Ok(m) => assert!(!m.entry_points.is_empty(), "{} has no entry point", f.path),
                Err(e) => failures.push(e.to_string()),
            }
        }
        assert!(
            failures.is_empty(),
            "shader failures:\n{}",
            failures.join("\n\n")
        );
    }

    /// The GL backend allows 16 storage buffers per shader stage, and so do many devices
    /// (Vulkan guarantees only 4; desktop GPUs and lavapipe allow far more). Every stage
    /// keeps within 16, so gpurad runs wherever that many are offered.
    #[test]
    fn every_stage_binds_at_most_16_storage_buffers() {
        let mut over = Vec::new();
        for f in stages() {
            let m = validate(f.path).unwrap();
            let n = reflect_bindings(f.path, &m)
                .unwrap()
                .iter()
                .filter(|b| b.kind != BindingKind::Uniform)
                .count();
            if n > 16 {
                over.push(format!("{}: {n}", f.path));
            }
        }
        assert!(over.is_empty(), "storage buffers over 16: {over:?}");
    }

    #[test]
    fn file_list_matches_the_wgsl_folder() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("wgsl");
        let mut on_disk = Vec::new();
        let mut dirs = vec![root.clone()];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.extension().is_some_and(|x| x == "wgsl") {
                    on_disk.push(
                        p.strip_prefix(&root)
                            .unwrap()
                            .to_string_lossy()
                            .replace('\\', "/"),
                    );
                }
            }
        }
        on_disk.sort();
        let mut listed: Vec<String> = FILES.iter().map(|f| f.path.to_string()).collect();
        listed.sort();
        assert_eq!(
            on_disk, listed,
            "src/gpu/shaders.rs FILES must list exactly wgsl/"
        );
    }

    #[test]
    fn overrides_become_constants_in_variants() {
        let src = compose_with("trace_closest.wgsl", &[("BVH_SPLIT", "false")]).unwrap();
        assert!(src.contains("const BVH_SPLIT: bool = false;"));
        assert!(!src.contains("override BVH_SPLIT"));
        validate_source("trace_closest.wgsl", &src).unwrap();
        assert!(compose_with("trace_closest.wgsl", &[("NO_SUCH", "1")]).is_err());
    }

    #[test]
    fn a_broken_shader_reports_its_span() {
        // A deliberately broken stage, kept beside the tests (not in wgsl/).
        let src = include_str!("../../tests/data/broken_shader.wgsl");
        let err = validate_source("t.wgsl", src).unwrap_err().to_string();
        assert!(err.contains("t.wgsl:3:"), "span missing: {err}");
    }
}
