// The lists a rasterised object's traces are dispatched over
// (raster_list.wgsl), all in one buffer for a view of `view` pixels
// (nlst::gpu::pixel_list_words): the decided list's and the walk list's
// counts, a slot per pixel of the view for each list, then a word per 4×2
// block of the object's screen rectangle, whose bits are the block's pixels
// in the decided list. The walk list holds pixels (x | y << 16); the decided
// list holds blocks, one per 8 invocations of its tracer, each taking the
// pixel of its bit: lavapipe runs 8 invocations in lock step, and a block's
// neighbouring pixels differ less in their work than 8 pixels that the
// list's atomic appends happened to pack together (docs/design.md, "Where
// lavapipe spends its time").

// The slots of each list.
fn list_slots(view: vec2<u32>) -> u32 {
    return view.x * view.y;
}

// Where the walk list's slots start.
fn walk_list_start(view: vec2<u32>) -> u32 {
    return 2u + list_slots(view);
}

// Where the blocks' words start.
fn block_masks_start(view: vec2<u32>) -> u32 {
    return 2u + 2u * list_slots(view);
}

// Blocks in a row of a rectangle `width` wide: rows of blocks, each block 4
// pixels across and 2 down.
fn blocks_across(width: u32) -> u32 {
    return (width + 3u) / 4u;
}

// The block of pixel `id` (relative to a rectangle `width` wide), and its
// bit there.
fn block_of(id: vec2<u32>, width: u32) -> u32 {
    return (id.y / 2u) * blocks_across(width) + id.x / 4u;
}

fn bit_in_block(id: vec2<u32>) -> u32 {
    return (id.y % 2u) * 4u + id.x % 4u;
}

// The pixel (relative to the rectangle) of bit `bit` of block `block`.
fn block_pixel(block: u32, bit: u32, width: u32) -> vec2<u32> {
    let across = blocks_across(width);
    return vec2<u32>((block % across) * 4u + bit % 4u, (block / across) * 2u + bit / 4u);
}
