#include "client/mcap/mcap_writer.h"

#include <zlib.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

namespace mambabev::client {
namespace {

constexpr char kMagic[] = "\x89MCAP0\r\n";
constexpr size_t kMagicBytes = 8;

enum Opcode : uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kMessageIndex = 0x07,
  kChunkIndex = 0x08,
  kStatistics = 0x0B,
  kSummaryOffset = 0x0E,
  kDataEnd = 0x0F,
};

// Little-endian primitives of the specification.
template <typename T>
void Put(std::string& out, T value) {
  for (size_t i = 0; i < sizeof(T); ++i) out.push_back(static_cast<char>((value >> (8 * i)) & 0xFF));
}
void PutString(std::string& out, const std::string& s) {
  Put<uint32_t>(out, static_cast<uint32_t>(s.size()));
  out += s;
}
// A record: opcode, uint64 content length, content.
std::string Record(uint8_t opcode, const std::string& content) {
  std::string out;
  out.push_back(static_cast<char>(opcode));
  Put<uint64_t>(out, content.size());
  out += content;
  return out;
}

uint32_t Crc32(uint32_t crc, const std::string& bytes) {
  return static_cast<uint32_t>(
      crc32(crc, reinterpret_cast<const Bytef*>(bytes.data()), static_cast<uInt>(bytes.size())));
}

}  // namespace

McapWriter::~McapWriter() {
  if (file_ != nullptr) Close();
}

bool McapWriter::Emit(const std::string& bytes) {
  if (!ok()) return false;
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size()) {
    error_ = std::string("write failed: ") + std::strerror(errno);
    return false;
  }
  offset_ += bytes.size();
  if (in_data_section_) data_crc_ = Crc32(data_crc_, bytes);
  return true;
}

bool McapWriter::Open(const std::string& path, const Options& options) {
  options_ = options;
  file_ = std::fopen(path.c_str(), "wb");
  if (file_ == nullptr) {
    error_ = path + ": " + std::strerror(errno);
    return false;
  }
  std::string header;
  PutString(header, options.profile);
  PutString(header, options.library);
  in_data_section_ = true;  // the data section's CRC starts at the first magic byte
  return Emit(std::string(kMagic, kMagicBytes)) && Emit(Record(kHeader, header));
}

uint16_t McapWriter::AddSchema(const std::string& name, const std::string& encoding,
                               const std::string& data) {
  const uint16_t id = static_cast<uint16_t>(schema_records_.size() + 1);
  std::string content;
  Put<uint16_t>(content, id);
  PutString(content, name);
  PutString(content, encoding);
  PutString(content, data);
  schema_records_.push_back(Record(kSchema, content));
  return Emit(schema_records_.back()) ? id : 0;
}

uint16_t McapWriter::AddChannel(const std::string& topic, const std::string& message_encoding,
                                uint16_t schema_id,
                                const std::map<std::string, std::string>& metadata) {
  const uint16_t id = static_cast<uint16_t>(channel_records_.size() + 1);
  std::string content;
  Put<uint16_t>(content, id);
  Put<uint16_t>(content, schema_id);
  PutString(content, topic);
  PutString(content, message_encoding);
  std::string map;
  for (const auto& [key, value] : metadata) {
    PutString(map, key);
    PutString(map, value);
  }
  PutString(content, map);  // a Map is its uint32 byte length and its entries
  channel_records_.push_back(Record(kChannel, content));
  return Emit(channel_records_.back()) ? id : 0;
}

bool McapWriter::Write(uint16_t channel_id, uint64_t log_time_ns, uint64_t publish_time_ns,
                       const std::string& data) {
  if (!ok()) return false;
  std::string content;
  Put<uint16_t>(content, channel_id);
  Put<uint32_t>(content, sequence_[channel_id]++);
  Put<uint64_t>(content, log_time_ns);
  Put<uint64_t>(content, publish_time_ns);
  content += data;
  if (chunk_.empty()) chunk_start_time_ = chunk_end_time_ = log_time_ns;
  chunk_start_time_ = std::min(chunk_start_time_, log_time_ns);
  chunk_end_time_ = std::max(chunk_end_time_, log_time_ns);
  chunk_index_[channel_id].emplace_back(log_time_ns, chunk_.size());
  chunk_ += Record(kMessage, content);
  if (message_count_ == 0) start_time_ = end_time_ = log_time_ns;
  start_time_ = std::min(start_time_, log_time_ns);
  end_time_ = std::max(end_time_, log_time_ns);
  ++message_count_;
  ++channel_message_counts_[channel_id];
  return chunk_.size() < options_.chunk_bytes || FlushChunk();
}

bool McapWriter::FlushChunk() {
  if (chunk_.empty()) return ok();
  ChunkIndex index;
  index.start_time = chunk_start_time_;
  index.end_time = chunk_end_time_;
  index.records_bytes = chunk_.size();
  std::string content;
  Put<uint64_t>(content, chunk_start_time_);
  Put<uint64_t>(content, chunk_end_time_);
  Put<uint64_t>(content, chunk_.size());  // uncompressed size
  Put<uint32_t>(content, Crc32(0, chunk_));
  PutString(content, "");                 // no compression
  Put<uint64_t>(content, chunk_.size());  // the records' (compressed) size
  content += chunk_;
  const std::string chunk = Record(kChunk, content);
  index.chunk_offset = offset_;
  index.chunk_length = chunk.size();
  if (!Emit(chunk)) return false;
  const uint64_t indexes_start = offset_;
  for (const auto& [channel, entries] : chunk_index_) {
    std::string message_index;
    Put<uint16_t>(message_index, channel);
    Put<uint32_t>(message_index, static_cast<uint32_t>(entries.size() * 16));
    for (const auto& [time, offset] : entries) {
      Put<uint64_t>(message_index, time);
      Put<uint64_t>(message_index, offset);
    }
    index.message_index_offsets[channel] = offset_;
    if (!Emit(Record(kMessageIndex, message_index))) return false;
  }
  index.message_index_length = offset_ - indexes_start;
  chunk_indexes_.push_back(index);
  chunk_.clear();
  chunk_index_.clear();
  return true;
}

bool McapWriter::Close() {
  if (file_ == nullptr) return false;
  FlushChunk();
  std::string data_end;
  Put<uint32_t>(data_end, data_crc_);  // every byte before the Data End record
  in_data_section_ = false;
  Emit(Record(kDataEnd, data_end));

  // The summary section, its offsets, and the footer; summary_crc covers them all up to the
  // footer's summary_offset_start.
  const uint64_t summary_start = offset_;
  std::string summary;
  struct Group {
    uint8_t opcode;
    uint64_t start, length;
  };
  std::vector<Group> groups;
  auto group = [&](uint8_t opcode, const std::vector<std::string>& records) {
    if (records.empty()) return;
    const uint64_t start = summary_start + summary.size();
    for (const std::string& r : records) summary += r;
    groups.push_back({opcode, start, summary_start + summary.size() - start});
  };
  group(kSchema, schema_records_);
  group(kChannel, channel_records_);
  std::string statistics;
  Put<uint64_t>(statistics, message_count_);
  Put<uint16_t>(statistics, static_cast<uint16_t>(schema_records_.size()));
  Put<uint32_t>(statistics, static_cast<uint32_t>(channel_records_.size()));
  Put<uint32_t>(statistics, 0);  // attachments
  Put<uint32_t>(statistics, 0);  // metadata
  Put<uint32_t>(statistics, static_cast<uint32_t>(chunk_indexes_.size()));
  Put<uint64_t>(statistics, start_time_);
  Put<uint64_t>(statistics, end_time_);
  std::string counts;
  for (const auto& [channel, n] : channel_message_counts_) {
    Put<uint16_t>(counts, channel);
    Put<uint64_t>(counts, n);
  }
  PutString(statistics, counts);
  group(kStatistics, {Record(kStatistics, statistics)});
  std::vector<std::string> chunk_index_records;
  for (const ChunkIndex& c : chunk_indexes_) {
    std::string content;
    Put<uint64_t>(content, c.start_time);
    Put<uint64_t>(content, c.end_time);
    Put<uint64_t>(content, c.chunk_offset);
    Put<uint64_t>(content, c.chunk_length);
    std::string offsets;
    for (const auto& [channel, offset] : c.message_index_offsets) {
      Put<uint16_t>(offsets, channel);
      Put<uint64_t>(offsets, offset);
    }
    PutString(content, offsets);
    Put<uint64_t>(content, c.message_index_length);
    PutString(content, "");
    Put<uint64_t>(content, c.records_bytes);  // compressed size
    Put<uint64_t>(content, c.records_bytes);  // uncompressed size
    chunk_index_records.push_back(Record(kChunkIndex, content));
  }
  group(kChunkIndex, chunk_index_records);
  const uint64_t summary_offset_start = summary_start + summary.size();
  for (const Group& g : groups) {
    std::string content;
    Put<uint8_t>(content, g.opcode);
    Put<uint64_t>(content, g.start);
    Put<uint64_t>(content, g.length);
    summary += Record(kSummaryOffset, content);
  }
  std::string footer;
  footer.push_back(static_cast<char>(kFooter));
  Put<uint64_t>(footer, 8 + 8 + 4);
  Put<uint64_t>(footer, summary_start);
  Put<uint64_t>(footer, summary_offset_start);
  Put<uint32_t>(footer, Crc32(Crc32(0, summary), footer));
  const bool written = Emit(summary) && Emit(footer) && Emit(std::string(kMagic, kMagicBytes));
  const bool closed = std::fclose(file_) == 0;
  file_ = nullptr;
  if (written && !closed) error_ = std::string("close failed: ") + std::strerror(errno);
  return ok();
}

}  // namespace mambabev::client
