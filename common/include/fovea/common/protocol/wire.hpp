#pragma once
// Bounds-checked little-endian byte writer and reader for the wire protocol: the shared byte layer
// of fovea/common/bytes.hpp under the protocol's names. The reader never reads past its span: every
// get checks the remaining length and latches an error instead.
#include "fovea/common/bytes.hpp"

namespace fovea::protocol {

using ByteWriter = fovea::bytes::ByteWriter;
using ByteReader = fovea::bytes::ByteReader;

}  // namespace fovea::protocol
