// SHA-256 as 64 lowercase hex digits (the same as `sha256sum`), on OpenSSL's EVP digests: the
// identity of a weights file (model/core/weights.h FileSha256) and the digests bearer tokens are
// kept as (server/grpc/tenant_auth.h).
//
//   std::string id = Sha256Hex("abc");  // "ba7816bf..."
//   Sha256 sha;  sha.Update(chunk1);  sha.Update(chunk2);  std::string id = sha.HexDigest();
//
// Header-only, so mambabev_base itself needs no OpenSSL: every target that includes it links
// OpenSSL::Crypto (CMake: find_package(OpenSSL REQUIRED); Debian: libssl-dev, at run time
// libssl3). Failures of OpenSSL itself (out of memory) throw std::runtime_error.
// Threading: a Sha256 is used by one thread at a time; Sha256Hex is safe to call concurrently.
#pragma once

#include <openssl/evp.h>

#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>

namespace mambabev {

namespace sha256_internal {

inline std::string Hex(const unsigned char* digest, unsigned int size) {
  static const char kHex[] = "0123456789abcdef";
  std::string hex;
  hex.reserve(2 * size);
  for (unsigned int i = 0; i < size; ++i) {
    hex += kHex[digest[i] >> 4];
    hex += kHex[digest[i] & 0xf];
  }
  return hex;
}

[[noreturn]] inline void Fail(const char* call) {
  throw std::runtime_error(std::string("SHA-256: OpenSSL ") + call + " failed");
}

}  // namespace sha256_internal

// Incremental SHA-256 of a byte stream: Update() any number of times, then HexDigest() once.
class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new()) {
    if (!ctx_ || EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) != 1)
      sha256_internal::Fail("EVP_DigestInit_ex");
  }

  void Update(std::string_view bytes) {
    if (EVP_DigestUpdate(ctx_.get(), bytes.data(), bytes.size()) != 1)
      sha256_internal::Fail("EVP_DigestUpdate");
  }

  // The digest of everything passed to Update(); ends the stream.
  std::string HexDigest() {
    unsigned char digest[EVP_MAX_MD_SIZE];
    unsigned int size = 0;
    if (EVP_DigestFinal_ex(ctx_.get(), digest, &size) != 1)
      sha256_internal::Fail("EVP_DigestFinal_ex");
    return sha256_internal::Hex(digest, size);
  }

 private:
  struct Free {
    void operator()(EVP_MD_CTX* ctx) const { EVP_MD_CTX_free(ctx); }
  };
  std::unique_ptr<EVP_MD_CTX, Free> ctx_;
};

// SHA-256 of `bytes`, 64 lowercase hex digits.
inline std::string Sha256Hex(std::string_view bytes) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int size = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest, &size, EVP_sha256(), nullptr) != 1)
    sha256_internal::Fail("EVP_Digest");
  return sha256_internal::Hex(digest, size);
}

}  // namespace mambabev
