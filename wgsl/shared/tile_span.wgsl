// The emitter tiles' span (wgsl/emitter_tiles.wgsl `list_main`, `span_main`): the covered
// tiles listed, each `tile` x `tile` pixels in row-major order, so span index j is pixel
// j mod tile^2 of listed tile j / tile^2. Keep in sync with src/trace.rs `CameraTiles::span`:
//   [SPAN_TILES] how many tiles are listed; [SPAN_LENGTH] the span's length, that x tile^2;
//   [SPAN_LIST + k] listed tile k, as ty x tiles_x + tx.
const SPAN_TILES: u32 = 0u;
const SPAN_LENGTH: u32 = 1u;
const SPAN_LIST: u32 = 2u;

// The image pixel (x, y) of span index j in listed tile `tile_index`; it may lie past the
// image's right or bottom edge in a tile there (the caller skips it).
fn span_pixel(tile_index: u32, j: u32, tile: u32, tiles_x: u32) -> vec2<u32> {
    let local = j % (tile * tile);
    return vec2<u32>((tile_index % tiles_x) * tile + local % tile,
                     (tile_index / tiles_x) * tile + local / tile);
}
