// SPDX-License-Identifier: Apache-2.0
/// @file langsvr_format.h
/// @brief The `.lsvr` scene file, version 1.0: byte layout for readers that do not link langsvr.
///
/// Plain C99 (only <stdint.h>), usable from C and C++. The full specification, with the meaning
/// of every section and the grid conventions, is docs/lsvr-format.md. In short:
///
///     offset 0        LangsvrFileHeader (64 bytes)
///     64-aligned      section 0 data, zero fill up to the next multiple of 64
///     64-aligned      section 1 data, ...
///     64-aligned      section table: section_count x LangsvrSectionEntry (56 bytes each)
///     file_size       end of file
///
/// All integers and floats are little-endian; floats are IEEE 754 binary32/binary64. Checksums
/// are CRC-32 (IEEE 802.3, as zlib's crc32()). The structs below have no implicit padding, so a
/// reader on a little-endian machine may memcpy the bytes into them; the sizes are checked at
/// compile time at the end of this file.
#ifndef LANGSVR_LANGSVR_FORMAT_H
#define LANGSVR_LANGSVR_FORMAT_H

#include <stdint.h>

/* ---- identification and versions ------------------------------------------------------------ */

/// The 8 magic bytes "LSVR\r\n\x1a\n" (the string literal also has a terminating NUL, not part of
/// the file). As in PNG, CR LF and LF catch line-ending conversion and ^Z stops DOS `type`.
#define LANGSVR_FORMAT_MAGIC "LSVR\r\n\x1a\n"
#define LANGSVR_FORMAT_MAGIC_SIZE 8

/// A reader of major M reads every file of major M, whatever its minor: a minor version only adds
/// sections and JSON fields, which older readers skip. A new major may change anything after the
/// magic and the two version fields.
#define LANGSVR_FORMAT_VERSION_MAJOR 1
#define LANGSVR_FORMAT_VERSION_MINOR 0

#define LANGSVR_FORMAT_HEADER_SIZE 64      ///< sizeof(LangsvrFileHeader), also stored in it
#define LANGSVR_FORMAT_ENTRY_SIZE 56       ///< sizeof(LangsvrSectionEntry)
#define LANGSVR_FORMAT_ALIGNMENT 64        ///< every section offset and the table offset
#define LANGSVR_FORMAT_TAG_SIZE 16         ///< bytes of LangsvrSectionEntry::tag
#define LANGSVR_FORMAT_HEADER_CRC_OFFSET 40  ///< offset of header_crc32 (zeroed while computing it)

/* ---- the file header: bytes [0, 64) ---------------------------------------------------------- */

typedef struct LangsvrFileHeader {
    uint8_t magic[8];        ///< @0  LANGSVR_FORMAT_MAGIC
    uint16_t version_major;  ///< @8  LANGSVR_FORMAT_VERSION_MAJOR (1)
    uint16_t version_minor;  ///< @10 LANGSVR_FORMAT_VERSION_MINOR (0)
    uint32_t header_size;    ///< @12 64
    uint64_t file_size;      ///< @16 total bytes of the file (detects truncation)
    uint64_t table_offset;   ///< @24 offset of the section table, a multiple of 64, >= 64
    uint32_t section_count;  ///< @32 entries in the table
    uint32_t table_crc32;    ///< @36 CRC-32 of the section_count * 56 table bytes
    uint32_t header_crc32;   ///< @40 CRC-32 of these 64 bytes with this field set to zero
    uint8_t reserved[20];    ///< @44 zero (readers of 1.x reject anything else)
} LangsvrFileHeader;

/* ---- one section table entry: 56 bytes ------------------------------------------------------- */

typedef struct LangsvrSectionEntry {
    char tag[16];       ///< @0  ASCII name (0x21..0x7e), NUL padded to 16 bytes; unique in a file
    uint32_t dtype;     ///< @16 LANGSVR_DTYPE_*
    uint32_t crc32;     ///< @20 CRC-32 of the section's `size` bytes
    uint64_t offset;    ///< @24 byte offset of the data, a multiple of 64, >= 64
    uint64_t size;      ///< @32 bytes of data (no padding included)
    uint64_t count;     ///< @40 elements: size / element size; bytes for JSON
    uint64_t reserved;  ///< @48 zero (readers of 1.x reject anything else)
} LangsvrSectionEntry;

/* ---- element types --------------------------------------------------------------------------- */

#define LANGSVR_DTYPE_U8 1    ///< uint8_t, 1 byte
#define LANGSVR_DTYPE_U32 2   ///< uint32_t, 4 bytes
#define LANGSVR_DTYPE_U64 3   ///< uint64_t, 8 bytes
#define LANGSVR_DTYPE_F32 4   ///< IEEE binary32, 4 bytes
#define LANGSVR_DTYPE_F64 5   ///< IEEE binary64, 8 bytes
#define LANGSVR_DTYPE_JSON 6  ///< UTF-8 JSON text (RFC 8259), no BOM, no NUL; count = size

/* ---- section tags (N voxels, M grid points) -------------------------------------------------- */

#define LANGSVR_TAG_META "meta"                ///< JSON object, required: format, grid, language, metadata
#define LANGSVR_TAG_GRID_PATHS "grid.paths"    ///< u64 [N], required: Morton path per voxel, strictly increasing
#define LANGSVR_TAG_GRID_LEVELS "grid.levels"  ///< u8 [N], required: level 1..16 per voxel
#define LANGSVR_TAG_DENSITY "density"          ///< f32 [M], required: raw density per grid point
#define LANGSVR_TAG_SH "sh"                    ///< f32 [N,16,3], required: SH coefficients, coefficient-major
#define LANGSVR_TAG_FEATURE "feature"          ///< f32 [N,feature_dim]: language latent (may be omitted if empty)
#define LANGSVR_TAG_CONFIDENCE "confidence"    ///< f32 [N], required: raw (pre-sigmoid) confidence
#define LANGSVR_TAG_CODEC_MEAN "codec.mean"    ///< f32 [input_dim]: required when meta has a "pca" codec
#define LANGSVR_TAG_CODEC_BASIS "codec.basis"  ///< f32 [latent_dim,input_dim]: required when meta has a "pca" codec
/// f32, required when meta has an "autoencoder" codec: the encoder's layers one after another,
/// each its weights [out,in] row-major then its biases [out]; the widths are meta's
/// language.codec.encoder_widths (input_dim ... latent_dim). ReLU between layers, none after the last.
#define LANGSVR_TAG_CODEC_ENCODER "codec.encoder"
/// f32, required when meta has an "autoencoder" codec: the decoder's layers, laid out as
/// codec.encoder, widths language.codec.decoder_widths (latent_dim ... input_dim).
#define LANGSVR_TAG_CODEC_DECODER "codec.decoder"
/// f32, required when meta has language.modulation {k, slots, hidden}: the feature modulation's
/// parameter groups e1 [k,M], e2 [M,k], conv0..2 weight [3,3,in,out] and bias [out], one after
/// another in that order (language/feature_modulation.h).
#define LANGSVR_TAG_MODULATION "model.modulation"
#define LANGSVR_TAG_NEGATIVES "negatives"      ///< f32 [4,input_dim], optional: canonical negative embeddings
#define LANGSVR_TAG_CAMERAS "cameras"          ///< JSON array, optional: cameras the scene was made from
#define LANGSVR_TAG_MODEL_PREFIX "model."      ///< reserved for network weights of later versions

/* ---- compile-time layout checks (C99: a negative array size fails) ---------------------------- */

typedef char langsvr_format_header_is_64_bytes[sizeof(LangsvrFileHeader) == LANGSVR_FORMAT_HEADER_SIZE ? 1 : -1];
typedef char langsvr_format_entry_is_56_bytes[sizeof(LangsvrSectionEntry) == LANGSVR_FORMAT_ENTRY_SIZE ? 1 : -1];

#endif /* LANGSVR_LANGSVR_FORMAT_H */
