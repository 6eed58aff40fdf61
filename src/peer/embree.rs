//! Embree 3 as a peer ray tracer (`--features embree`; Debian: `apt-get install -y
//! libembree-dev`, which provides libembree3 3.13.5). The FFI below declares by hand the
//! few `rtc*` functions and the structs gpurad needs, transcribed from
//! /usr/include/embree3 (rtcore_common.h, rtcore_ray.h, rtcore_scene.h, rtcore_geometry.h,
//! rtcore_buffer.h, rtcore_device.h of 3.13.5, whose config has
//! RTC_MAX_INSTANCE_LEVEL_COUNT 1 and RTC_MIN_WIDTH 0); no bindgen.
//!
//! One triangle geometry holds the whole soup with trivial indices (3i, 3i+1, 3i+2), so
//! Embree's primID is gpurad's triangle index. The scene uses Embree's defaults (medium
//! build quality, no robust flag): the configuration applications ship with.

use super::{RayPeer, par_chunks};
use crate::trace::{Hit, MISS, Ray};
use crate::{Error, Result};
use std::ffi::{CStr, c_char, c_uint, c_void};

mod ffi {
    use std::ffi::{c_char, c_uint, c_void};

    pub type RTCDevice = *mut c_void;
    pub type RTCScene = *mut c_void;
    pub type RTCGeometry = *mut c_void;

    // enum values (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h).
    pub const RTC_ERROR_NONE: c_uint = 0;
    pub const RTC_GEOMETRY_TYPE_TRIANGLE: c_uint = 0;
    pub const RTC_BUFFER_TYPE_INDEX: c_uint = 0;
    pub const RTC_BUFFER_TYPE_VERTEX: c_uint = 1;
    pub const RTC_FORMAT_UINT3: c_uint = 0x5003;
    pub const RTC_FORMAT_FLOAT3: c_uint = 0x9003;
    pub const RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT: c_uint = 0;
    pub const RTC_INVALID_GEOMETRY_ID: c_uint = u32::MAX;

    /// rtcore_common.h `struct RTCIntersectContext` with one instance level and no
    /// minimum width.
    #[repr(C)]
    pub struct RTCIntersectContext {
        pub flags: c_uint,
        pub filter: Option<unsafe extern "C" fn(*const c_void)>,
        pub inst_id: [c_uint; 1],
    }

    /// rtcore_ray.h `struct RTC_ALIGN(16) RTCRay`.
    #[repr(C, align(16))]
    #[derive(Clone, Copy)]
    pub struct RTCRay {
        pub org: [f32; 3],
        pub tnear: f32,
        pub dir: [f32; 3],
        pub time: f32,
        pub tfar: f32,
        pub mask: c_uint,
        pub id: c_uint,
        pub flags: c_uint,
    }

    /// rtcore_ray.h `struct RTC_ALIGN(16) RTCHit`.
    #[repr(C, align(16))]
    #[derive(Clone, Copy)]
    pub struct RTCHit {
        pub ng: [f32; 3],
        pub u: f32,
        pub v: f32,
        pub prim_id: c_uint,
        pub geom_id: c_uint,
        pub inst_id: [c_uint; 1],
    }

    /// rtcore_ray.h `struct RTCRayHit`.
    #[repr(C)]
    #[derive(Clone, Copy)]
    pub struct RTCRayHit {
        pub ray: RTCRay,
        pub hit: RTCHit,
    }

    const _: () = assert!(std::mem::size_of::<RTCRay>() == 48);
    const _: () = assert!(std::mem::size_of::<RTCHit>() == 32);
    const _: () = assert!(std::mem::size_of::<RTCRayHit>() == 80);
    const _: () = assert!(std::mem::size_of::<RTCIntersectContext>() == 24);

    #[link(name = "embree3")]
    unsafe extern "C" {
        pub fn rtcNewDevice(config: *const c_char) -> RTCDevice;
        pub fn rtcReleaseDevice(device: RTCDevice);
        pub fn rtcGetDeviceError(device: RTCDevice) -> c_uint;
        pub fn rtcGetDeviceProperty(device: RTCDevice, prop: c_uint) -> isize;
        pub fn rtcNewScene(device: RTCDevice) -> RTCScene;
        pub fn rtcReleaseScene(scene: RTCScene);
        pub fn rtcAttachGeometry(scene: RTCScene, geometry: RTCGeometry) -> c_uint;
        pub fn rtcCommitScene(scene: RTCScene);
        pub fn rtcNewGeometry(device: RTCDevice, ty: c_uint) -> RTCGeometry;
        pub fn rtcReleaseGeometry(geometry: RTCGeometry);
        pub fn rtcCommitGeometry(geometry: RTCGeometry);
        pub fn rtcSetNewGeometryBuffer(
            geometry: RTCGeometry,
            ty: c_uint,
            slot: c_uint,
            format: c_uint,
            byte_stride: usize,
            item_count: usize,
        ) -> *mut c_void;
        pub fn rtcIntersect1(
            scene: RTCScene,
            context: *mut RTCIntersectContext,
            rayhit: *mut RTCRayHit,
        );
    }

    /// rtcore_device.h RTC_DEVICE_PROPERTY_VERSION.
    pub const RTC_DEVICE_PROPERTY_VERSION: c_uint = 0;
}

/// An Embree device and, after `build`, its scene over one triangle soup.
pub struct Embree {
    device: ffi::RTCDevice,
    scene: Option<ffi::RTCScene>,
    version: String,
}

// SAFETY: Embree devices and committed scenes are thread-safe for queries
// (rtcIntersect1 may be called from any number of threads on a committed scene); gpurad
// builds and releases from one thread at a time (`build` and `drop` take `&mut self`).
unsafe impl Send for Embree {}
// SAFETY: as above: `&self` only allows `closest`, i.e. concurrent rtcIntersect1 calls.
unsafe impl Sync for Embree {}

impl Embree {
    /// A device with Embree's default configuration (all hardware threads for builds).
    pub fn new() -> Result<Embree> {
        let config: &CStr = c"";
        // SAFETY: a NUL-terminated configuration string that outlives the call.
        let device = unsafe { ffi::rtcNewDevice(config.as_ptr() as *const c_char) };
        if device.is_null() {
            return Err(Error::Peer("Embree: rtcNewDevice failed".into()));
        }
        // SAFETY: the device is valid; the property is a plain integer.
        let v = unsafe { ffi::rtcGetDeviceProperty(device, ffi::RTC_DEVICE_PROPERTY_VERSION) };
        Ok(Embree {
            device,
            scene: None,
            version: format!("{}.{}.{}", v / 10000, v / 100 % 100, v % 100),
        })
    }

    fn check(&self, what: &str) -> Result<()> {
        // SAFETY: the device is valid for the lifetime of self.
        let e = unsafe { ffi::rtcGetDeviceError(self.device) };
        if e != ffi::RTC_ERROR_NONE {
            return Err(Error::Peer(format!("Embree: {what}: error code {e}")));
        }
        Ok(())
    }

    fn release_scene(&mut self) {
        if let Some(s) = self.scene.take() {
            // SAFETY: the scene came from rtcNewScene and is released once.
            unsafe { ffi::rtcReleaseScene(s) };
        }
    }

    fn trace(&self, rays: &[Ray], hits: &mut [Hit], flags: c_uint) {
        let Some(scene) = self.scene else {
            hits.fill(Hit {
                t: 0.0,
                tri: MISS,
                u: 0.0,
                v: 0.0,
            });
            return;
        };
        let scene = SendPtr(scene);
        par_chunks(rays, hits, |rays, hits| {
            let scene = scene.get();
            let mut ctx = ffi::RTCIntersectContext {
                flags,
                filter: None,
                inst_id: [ffi::RTC_INVALID_GEOMETRY_ID],
            };
            for (r, h) in rays.iter().zip(hits) {
                let mut rh = ffi::RTCRayHit {
                    ray: ffi::RTCRay {
                        org: r.origin,
                        tnear: r.tmin,
                        dir: r.dir,
                        time: 0.0,
                        tfar: r.tmax,
                        mask: u32::MAX,
                        id: 0,
                        flags: 0,
                    },
                    hit: ffi::RTCHit {
                        ng: [0.0; 3],
                        u: 0.0,
                        v: 0.0,
                        prim_id: ffi::RTC_INVALID_GEOMETRY_ID,
                        geom_id: ffi::RTC_INVALID_GEOMETRY_ID,
                        inst_id: [ffi::RTC_INVALID_GEOMETRY_ID],
                    },
                };
                // SAFETY: a committed scene, an initialised context and ray-hit, both
                // aligned as Embree requires (16 bytes, from the repr above).
                unsafe { ffi::rtcIntersect1(scene, &mut ctx, &mut rh) };
                *h = if rh.hit.geom_id == ffi::RTC_INVALID_GEOMETRY_ID {
                    Hit {
                        t: 0.0,
                        tri: MISS,
                        u: 0.0,
                        v: 0.0,
                    }
                } else {
                    Hit {
                        t: rh.ray.tfar,
                        tri: rh.hit.prim_id,
                        u: rh.hit.u,
                        v: rh.hit.v,
                    }
                };
            }
        });
    }
}

/// A scene handle moved into the tracing threads (see the Send/Sync reasons on `Embree`).
#[derive(Clone, Copy)]
struct SendPtr(*mut c_void);
// SAFETY: a committed Embree scene may be queried from any thread.
unsafe impl Send for SendPtr {}
// SAFETY: as above.
unsafe impl Sync for SendPtr {}
impl SendPtr {
    /// Through a method, so closures capture the wrapper (Send) rather than its field.
    fn get(self) -> *mut c_void {
        self.0
    }
}

impl RayPeer for Embree {
    fn name(&self) -> String {
        format!(
            "Embree {} (rtcIntersect1, {} threads)",
            self.version,
            super::threads()
        )
    }

    fn build(&mut self, positions: &[f32]) -> Result<()> {
        self.release_scene();
        let n = positions.len() / 9;
        // SAFETY: every call gets the valid device / geometry / scene made just before;
        // the buffers Embree returns hold `item_count` items of the stride asked for, and
        // are written within those bounds before the commit.
        unsafe {
            let geom = ffi::rtcNewGeometry(self.device, ffi::RTC_GEOMETRY_TYPE_TRIANGLE);
            if geom.is_null() {
                self.check("rtcNewGeometry")?;
                return Err(Error::Peer("Embree: rtcNewGeometry failed".into()));
            }
            let verts = ffi::rtcSetNewGeometryBuffer(
                geom,
                ffi::RTC_BUFFER_TYPE_VERTEX,
                0,
                ffi::RTC_FORMAT_FLOAT3,
                12,
                n * 3,
            ) as *mut f32;
            let index = ffi::rtcSetNewGeometryBuffer(
                geom,
                ffi::RTC_BUFFER_TYPE_INDEX,
                0,
                ffi::RTC_FORMAT_UINT3,
                12,
                n,
            ) as *mut u32;
            if verts.is_null() || index.is_null() {
                ffi::rtcReleaseGeometry(geom);
                self.check("rtcSetNewGeometryBuffer")?;
                return Err(Error::Peer(format!("Embree: no buffers for {n} triangles")));
            }
            std::ptr::copy_nonoverlapping(positions.as_ptr(), verts, n * 9);
            let index = std::slice::from_raw_parts_mut(index, n * 3);
            for (i, x) in index.iter_mut().enumerate() {
                *x = i as u32;
            }
            ffi::rtcCommitGeometry(geom);
            let scene = ffi::rtcNewScene(self.device);
            ffi::rtcAttachGeometry(scene, geom);
            // The scene holds its own reference.
            ffi::rtcReleaseGeometry(geom);
            ffi::rtcCommitScene(scene);
            self.scene = Some(scene);
        }
        self.check("scene build")
    }

    fn closest(&self, rays: &[Ray], hits: &mut [Hit]) {
        self.trace(rays, hits, ffi::RTC_INTERSECT_CONTEXT_FLAG_INCOHERENT);
    }
}

impl Drop for Embree {
    fn drop(&mut self) {
        self.release_scene();
        // SAFETY: the device came from rtcNewDevice; its scenes are released above.
        unsafe { ffi::rtcReleaseDevice(self.device) };
    }
}
