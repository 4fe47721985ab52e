// An MCAP writer (mcap.dev/spec, major version 0), written from the specification: the file a
// recording of a served scene goes to, readable by Foxglove, Lichtblick, Rerun and the `mcap`
// tools.
//
// Layout: magic, Header, then the data section: every Schema and Channel record as it is added,
// and the messages in Chunks (uncompressed) of about `chunk_bytes`, each followed by its Message
// Index records; then Data End, the summary section (every Schema and Channel again,
// Statistics, one Chunk Index per chunk), the Summary Offset section, Footer and magic. So a
// reader can seek by time through the chunk indexes, and a file cut short still holds every
// complete chunk. Every CRC (chunk records, data section, summary) is computed.
//
// Units: log and publish times are nanoseconds (the writer does not interpret them; a recording
// uses the frames' timestamps). Ids: schemas and channels are numbered from 1 in the order added.
//
// Threading: one thread at a time. Errors: every call returns false once a write to the file
// failed (error() says why); nothing is written after that.
#pragma once

#include <cstdint>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

namespace mambabev::client {

class McapWriter {
 public:
  struct Options {
    std::string profile;                  // Header.profile ("" for none)
    std::string library = "mambabev";     // Header.library
    size_t chunk_bytes = 1 << 20;         // a chunk is closed once its records pass this
  };

  McapWriter() = default;
  ~McapWriter();  // Close() if open
  McapWriter(const McapWriter&) = delete;
  McapWriter& operator=(const McapWriter&) = delete;

  // Creates (truncates) `path` and writes the magic and Header.
  bool Open(const std::string& path, const Options& options);
  // A schema (`encoding` e.g. "jsonschema"); returns its id (>= 1), or 0 after a failure.
  uint16_t AddSchema(const std::string& name, const std::string& encoding, const std::string& data);
  // A channel on `schema_id` (0: none); returns its id (>= 1), or 0 after a failure.
  uint16_t AddChannel(const std::string& topic, const std::string& message_encoding,
                      uint16_t schema_id, const std::map<std::string, std::string>& metadata = {});
  // One message on `channel_id`, in the current chunk.
  bool Write(uint16_t channel_id, uint64_t log_time_ns, uint64_t publish_time_ns,
             const std::string& data);
  // Writes the last chunk, the summary and footer, and closes the file.
  bool Close();

  bool ok() const { return error_.empty(); }
  const std::string& error() const { return error_; }

 private:
  struct ChunkIndex {
    uint64_t start_time = 0, end_time = 0;
    uint64_t chunk_offset = 0, chunk_length = 0;
    std::map<uint16_t, uint64_t> message_index_offsets;
    uint64_t message_index_length = 0;
    uint64_t records_bytes = 0;
  };

  // Appends `bytes` to the file (and to the data section's CRC while the data section is open).
  bool Emit(const std::string& bytes);
  bool FlushChunk();

  std::FILE* file_ = nullptr;
  std::string error_;
  Options options_;
  uint64_t offset_ = 0;        // bytes written so far
  uint32_t data_crc_ = 0;      // CRC32 of the data section, running
  bool in_data_section_ = false;
  std::vector<std::string> schema_records_;   // to repeat in the summary
  std::vector<std::string> channel_records_;
  // The open chunk: its records, their time range, and each channel's (time, offset) index.
  std::string chunk_;
  uint64_t chunk_start_time_ = 0, chunk_end_time_ = 0;
  std::map<uint16_t, std::vector<std::pair<uint64_t, uint64_t>>> chunk_index_;
  std::vector<ChunkIndex> chunk_indexes_;
  // Statistics.
  uint64_t message_count_ = 0;
  uint64_t start_time_ = 0, end_time_ = 0;
  std::map<uint16_t, uint64_t> channel_message_counts_;
  std::map<uint16_t, uint32_t> sequence_;
};

}  // namespace mambabev::client
