// Matrix-vector products for sampling at batch 1-2: y [M, N] = x [M, K] @ W [N, K]^T with M small.
//
// At one prompt and its CFG row every sampling step multiplies each weight once or twice, so a step
// costs the time its weights take to stream from memory. Two things make the stream fast here:
// the weights are packed so that a thread reads one sequential run of memory (blocks of four
// output rows, their next 16 or 8 inputs side by side: one 64-byte line of int8, two of fp32), with
// a software prefetch ahead of it; and the arithmetic per byte is small enough for AVX2 to keep up.
//
// int8: weights symmetric with one scale per output row and 64 inputs, activations rounded per call
// to int16 with one symmetric scale per row (15 bits, where dynamic int8 kernels on AVX2 keep 7);
// products widened by vpmaddwd and summed exactly in int32 within a group. fp32: fused multiply-adds.
// Without AVX2 the same packing is read by plain loops (correct, not fast).
#include <torch/extension.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>
#ifdef __AVX2__
#include <immintrin.h>
#endif

namespace {

constexpr int64_t kRows = 4;          // output rows per packed block
constexpr int64_t kChunk8 = 16;       // int8 inputs per row per step: the block's step is one 64-byte line
constexpr int64_t kChunk32 = 8;       // fp32 inputs per row per step: two lines
constexpr int64_t kGroup = 64;         // int8 inputs per weight scale (an int32 lane sums them exactly)
constexpr int64_t kFlush = 4096;      // fp32 inputs summed per pass of the plain loops
constexpr int64_t kPrefetch = 2048;   // bytes read ahead of the stream
constexpr int64_t kGrain = 8;         // blocks per task of the thread pool

int64_t round_up(int64_t n, int64_t m) { return (n + m - 1) / m * m; }

// Each row of x [M, K] to int16 [M, Kp] (zeros beyond K) with one symmetric scale per row; rounding
// to nearest even, as the vector path's vcvtps2dq does.
void quantize_rows(const float* x, int64_t M, int64_t K, int64_t Kp, int16_t* q, float* scales) {
  for (int64_t m = 0; m < M; ++m) {
    const float* row = x + m * K;
    int16_t* out = q + m * Kp;
    int64_t k = 0;
    float amax = 0.f;
#ifdef __AVX2__
    const __m256 sign = _mm256_set1_ps(-0.f);
    __m256 vmax = _mm256_setzero_ps();
    for (; k + 8 <= K; k += 8) vmax = _mm256_max_ps(vmax, _mm256_andnot_ps(sign, _mm256_loadu_ps(row + k)));
    float lanes[8];
    _mm256_storeu_ps(lanes, vmax);
    for (float v : lanes) amax = std::max(amax, v);
#endif
    for (; k < K; ++k) amax = std::max(amax, std::fabs(row[k]));
    const float s = amax > 0.f ? amax / 32767.f : 1.f;
    const float inv = 1.f / s;
    k = 0;
#ifdef __AVX2__
    const __m256 vinv = _mm256_set1_ps(inv);
    for (; k + 16 <= K; k += 16) {
      const __m256i lo = _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_loadu_ps(row + k), vinv));
      const __m256i hi = _mm256_cvtps_epi32(_mm256_mul_ps(_mm256_loadu_ps(row + k + 8), vinv));
      // packs works within 128-bit lanes: restore the order of the 16 values
      const __m256i packed = _mm256_permute4x64_epi64(_mm256_packs_epi32(lo, hi), 0xD8);
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + k), packed);
    }
#endif
    for (; k < K; ++k) out[k] = static_cast<int16_t>(std::nearbyint(row[k] * inv));
    std::fill(out + K, out + Kp, int16_t{0});
    scales[m] = s;
  }
}

#ifdef __AVX2__
inline float hsum(__m256 v) {
  __m128 s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  s = _mm_add_ps(s, _mm_movehl_ps(s, s));
  s = _mm_add_ss(s, _mm_movehdup_ps(s));
  return _mm_cvtss_f32(s);
}

// One block of four int8 rows (their scales sb [groups][4]) against MB activation rows -> acc [4][MB]
// (without the activations' scales).
template <int MB>
void block_int8(const int8_t* wb, const float* sb, const int16_t* xq, int64_t Kp, float* acc) {
  __m256 total[kRows][MB];
  for (auto& r : total)
    for (auto& v : r) v = _mm256_setzero_ps();
  for (int64_t g = 0; g < Kp / kGroup; ++g) {
    __m256i sum[kRows][MB];
    for (auto& r : sum)
      for (auto& v : r) v = _mm256_setzero_si256();
    for (int64_t k = g * kGroup; k < (g + 1) * kGroup; k += kChunk8) {
      const int8_t* line = wb + k * kRows;
      _mm_prefetch(reinterpret_cast<const char*>(line) + kPrefetch, _MM_HINT_T0);
      __m256i a[MB];
      for (int j = 0; j < MB; ++j) a[j] = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(xq + j * Kp + k));
      for (int i = 0; i < kRows; ++i) {
        const __m256i w = _mm256_cvtepi8_epi16(_mm_load_si128(reinterpret_cast<const __m128i*>(line + i * kChunk8)));
        for (int j = 0; j < MB; ++j) sum[i][j] = _mm256_add_epi32(sum[i][j], _mm256_madd_epi16(w, a[j]));
      }
    }
    for (int i = 0; i < kRows; ++i) {
      const __m256 scale = _mm256_set1_ps(sb[g * kRows + i]);
      for (int j = 0; j < MB; ++j) total[i][j] = _mm256_fmadd_ps(_mm256_cvtepi32_ps(sum[i][j]), scale, total[i][j]);
    }
  }
  for (int i = 0; i < kRows; ++i)
    for (int j = 0; j < MB; ++j) acc[i * MB + j] = hsum(total[i][j]);
}

template <int MB>
void block_fp32(const float* wb, const float* x, int64_t Kp, float* acc) {
  __m256 sum[kRows][MB];
  for (auto& r : sum)
    for (auto& v : r) v = _mm256_setzero_ps();
  for (int64_t k = 0; k < Kp; k += kChunk32) {
    const float* line = wb + k * kRows;
    _mm_prefetch(reinterpret_cast<const char*>(line) + kPrefetch, _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(line) + kPrefetch + 64, _MM_HINT_T0);
    __m256 a[MB];
    for (int j = 0; j < MB; ++j) a[j] = _mm256_loadu_ps(x + j * Kp + k);
    for (int i = 0; i < kRows; ++i) {
      const __m256 w = _mm256_load_ps(line + i * kChunk32);
      for (int j = 0; j < MB; ++j) sum[i][j] = _mm256_fmadd_ps(w, a[j], sum[i][j]);
    }
  }
  for (int i = 0; i < kRows; ++i)
    for (int j = 0; j < MB; ++j) acc[i * MB + j] = hsum(sum[i][j]);
}
#endif

// The packed layout [blocks, Kp / chunk, 4, chunk] read by plain loops; int8 scaled per group (sb).
template <typename W, typename X>
void block_plain(const W* wb, const float* sb, const X* x, int64_t Kp, int64_t chunk, int MB, float* acc) {
  const int64_t group = sb ? kGroup : kFlush;
  for (int i = 0; i < kRows; ++i)
    for (int j = 0; j < MB; ++j) {
      double total = 0.0;
      for (int64_t k0 = 0; k0 < Kp; k0 += group) {
        double sum = 0.0;
        for (int64_t k = k0; k < std::min(Kp, k0 + group); ++k)
          sum += double(wb[(k / chunk) * chunk * kRows + i * chunk + k % chunk]) * double(x[j * Kp + k]);
        total += sb ? sum * sb[(k0 / kGroup) * kRows + i] : sum;
      }
      acc[i * MB + j] = float(total);
    }
}

// weight [N, K] -> [ceil(N / 4), Kp / chunk, 4, chunk], rows and inputs zero-padded (int8: Kp a
// multiple of the scale group, fp32: of the chunk).
torch::Tensor pack(const torch::Tensor& weight) {
  TORCH_CHECK(weight.dim() == 2, "pack: weight must be [N, K], got ", weight.sizes());
  const bool int8 = weight.scalar_type() == torch::kInt8;
  TORCH_CHECK(int8 || weight.scalar_type() == torch::kFloat32, "pack: weight must be int8 or float32");
  const int64_t chunk = int8 ? kChunk8 : kChunk32;
  const int64_t N = weight.size(0), K = weight.size(1), Np = round_up(N, kRows);
  const int64_t Kp = round_up(K, int8 ? kGroup : chunk);
  auto padded = torch::zeros({Np, Kp}, weight.options());
  padded.narrow(0, 0, N).narrow(1, 0, K).copy_(weight);
  return padded.view({Np / kRows, kRows, Kp / chunk, chunk}).permute({0, 2, 1, 3}).contiguous();
}

// y [M, N] = x [M, K] fp32 (contiguous) against a packed weight of N rows (int8: with its scales
// packed as [blocks, Kp / 64, 4]).
void linear_into(const float* x, int64_t M, int64_t K, const torch::Tensor& packed, int64_t N,
                 const float* scale, float* y) {
  TORCH_CHECK(packed.dim() == 4 && packed.size(2) == kRows, "linear: not a packed weight");
  const bool int8 = packed.scalar_type() == torch::kInt8;
  TORCH_CHECK(int8 == (scale != nullptr), "linear: an int8 weight needs its scales, an fp32 one none");
  const int64_t blocks = packed.size(0), chunk = packed.size(3), Kp = packed.size(1) * chunk;
  TORCH_CHECK(K <= Kp && Kp - K < (int8 ? kGroup : chunk) && N <= blocks * kRows && N > (blocks - 1) * kRows,
              "linear: x [", M, ", ", K, "] does not match the packed weight of ", N, " rows");
  if (M == 0) return;
  std::vector<int16_t> xq;
  std::vector<float> xpad, xs;
  if (int8) {
    xq.resize(M * Kp);
    xs.resize(M);
    quantize_rows(x, M, K, Kp, xq.data(), xs.data());
  } else if (Kp != K) {
    xpad.assign(M * Kp, 0.f);
    for (int64_t m = 0; m < M; ++m) std::copy(x + m * K, x + (m + 1) * K, xpad.data() + m * Kp);
    x = xpad.data();
  }
  const void* w = packed.data_ptr();
  at::parallel_for(0, blocks, kGrain, [&](int64_t begin, int64_t end) {
    float acc[kRows * 2];
    for (int64_t b = begin; b < end; ++b) {
      for (int64_t m = 0; m < M;) {
        const int MB = m + 1 < M ? 2 : 1;
        if (int8) {
          const int8_t* wb = static_cast<const int8_t*>(w) + b * kRows * Kp;
          const float* sb = scale + b * kRows * (Kp / kGroup);
          const int16_t* xr = xq.data() + m * Kp;
#ifdef __AVX2__
          MB == 2 ? block_int8<2>(wb, sb, xr, Kp, acc) : block_int8<1>(wb, sb, xr, Kp, acc);
#else
          block_plain(wb, sb, xr, Kp, chunk, MB, acc);
#endif
        } else {
          const float* wb = static_cast<const float*>(w) + b * kRows * Kp;
          const float* xr = x + m * Kp;
#ifdef __AVX2__
          MB == 2 ? block_fp32<2>(wb, xr, Kp, acc) : block_fp32<1>(wb, xr, Kp, acc);
#else
          block_plain(wb, static_cast<const float*>(nullptr), xr, Kp, chunk, MB, acc);
#endif
        }
        for (int i = 0; i < kRows && b * kRows + i < N; ++i) {
          const int64_t o = b * kRows + i;
          for (int j = 0; j < MB; ++j)
            y[(m + j) * N + o] = int8 ? acc[i * MB + j] * xs[m + j] : acc[i * MB + j];
        }
        m += MB;
      }
    }
  });
}

const float* scale_ptr(const c10::optional<torch::Tensor>& scale) {
  return scale.has_value() ? scale->data_ptr<float>() : nullptr;
}

// x [M, K] fp32 @ a packed weight (N rows; int8: its packed scales) -> [M, N] fp32.
torch::Tensor linear(const torch::Tensor& x, const torch::Tensor& packed, int64_t N,
                     const c10::optional<torch::Tensor>& scale) {
  TORCH_CHECK(x.dim() == 2 && x.scalar_type() == torch::kFloat32, "linear: x must be [M, K] float32");
  auto xc = x.contiguous();
  auto out = torch::empty({x.size(0), N}, x.options());
  linear_into(xc.data_ptr<float>(), x.size(0), x.size(1), packed, N, scale_ptr(scale), out.data_ptr<float>());
  return out;
}

// y = x / rms(x) * weight over rows of n (weight may be null: no gain).
void rms_norm(const float* x, int64_t rows, int64_t n, const float* weight, float eps, float* y) {
  for (int64_t r = 0; r < rows; ++r) {
    const float* xr = x + r * n;
    double ss = 0.0;
    for (int64_t i = 0; i < n; ++i) ss += double(xr[i]) * xr[i];
    const float inv = 1.f / std::sqrt(float(ss / n) + eps);
    for (int64_t i = 0; i < n; ++i) y[r * n + i] = xr[i] * inv * (weight ? weight[i] : 1.f);
  }
}

// One transformer block (models.blocks.TransformerBlock, fused as fast.FusedBlock) at one new position
// per row: x [B, W] -> [B, W]. Pre-norm; q/k/v in one matrix; QK-norm (qk_norm [H + KV, D] gains) and
// rotate-half RoPE (cos, sin [B or 1, D/2]: this position's rows); k and v written to the caches
// [B, KV, capacity, D] at slot; grouped-query attention of the new query over slots 0..slot
// (key_valid [B, slot + 1] where given, else all), scaled by 1/sqrt(D); SwiGLU feed-forward.
torch::Tensor block_step(const torch::Tensor& x_in, const torch::Tensor& attn_norm, const torch::Tensor& ffn_norm,
                         const torch::Tensor& qk_norm, double eps, double qk_eps,
                         const torch::Tensor& qkv, const c10::optional<torch::Tensor>& qkv_scale,
                         const torch::Tensor& o_proj, const c10::optional<torch::Tensor>& o_scale,
                         const torch::Tensor& gate_up, const c10::optional<torch::Tensor>& gate_up_scale,
                         const torch::Tensor& down, const c10::optional<torch::Tensor>& down_scale,
                         const torch::Tensor& cos, const torch::Tensor& sin, torch::Tensor cache_k,
                         torch::Tensor cache_v, int64_t slot, const c10::optional<torch::Tensor>& key_valid,
                         int64_t heads, int64_t kv_heads, int64_t head_dim, int64_t hidden) {
  TORCH_CHECK(x_in.dim() == 2 && x_in.scalar_type() == torch::kFloat32, "block_step: x must be [B, W] float32");
  const int64_t B = x_in.size(0), W = x_in.size(1), D = head_dim, half = D / 2;
  const int64_t HQ = heads * D, HKV = kv_heads * D, cap = cache_k.size(2);
  TORCH_CHECK(cache_k.is_contiguous() && cache_v.is_contiguous() && cache_k.scalar_type() == torch::kFloat32 &&
                  cache_k.size(0) == B && cache_k.size(1) == kv_heads && cache_k.size(3) == D && slot < cap,
              "block_step: caches must be [B, KV, capacity > slot, D] float32, contiguous");
  auto cs = cos.contiguous(), sn = sin.contiguous();
  TORCH_CHECK(cs.size(-1) == half && (cs.numel() == half || cs.numel() == B * half), "block_step: bad rotary rows");
  c10::optional<torch::Tensor> valid;
  if (key_valid.has_value()) {
    valid = key_valid->to(torch::kBool).contiguous();
    TORCH_CHECK(valid->numel() == B * (slot + 1), "block_step: key_valid must be [B, slot + 1]");
  }
  auto out = x_in.contiguous().clone();
  float* x = out.data_ptr<float>();
  std::vector<float> h(B * W), qkv_out(B * (HQ + 2 * HKV)), attn(B * HQ), ffn(B * 2 * hidden), act(B * hidden),
      delta(B * W);
  // attention
  rms_norm(x, B, W, attn_norm.data_ptr<float>(), float(eps), h.data());
  linear_into(h.data(), B, W, qkv, HQ + 2 * HKV, scale_ptr(qkv_scale), qkv_out.data());
  const float* gq = qk_norm.data_ptr<float>();
  float* kc = cache_k.data_ptr<float>();
  float* vc = cache_v.data_ptr<float>();
  const float scale = 1.f / std::sqrt(float(D));
  std::vector<float> qk(D), scores(slot + 1);
  for (int64_t b = 0; b < B; ++b) {
    float* row = qkv_out.data() + b * (HQ + 2 * HKV);
    const float* c = cs.data_ptr<float>() + (cs.numel() == half ? 0 : b * half);
    const float* s = sn.data_ptr<float>() + (sn.numel() == half ? 0 : b * half);
    for (int64_t head = 0; head < heads + kv_heads; ++head) {  // QK-norm and RoPE, in place
      float* v = row + head * D;
      rms_norm(v, 1, D, gq + head * D, float(qk_eps), qk.data());
      for (int64_t i = 0; i < half; ++i) {
        v[i] = qk[i] * c[i] - qk[i + half] * s[i];
        v[i + half] = qk[i + half] * c[i] + qk[i] * s[i];
      }
    }
    for (int64_t g = 0; g < kv_heads; ++g) {
      std::copy(row + HQ + g * D, row + HQ + (g + 1) * D, kc + ((b * kv_heads + g) * cap + slot) * D);
      std::copy(row + HQ + HKV + g * D, row + HQ + HKV + (g + 1) * D, vc + ((b * kv_heads + g) * cap + slot) * D);
    }
    const bool* ok = valid.has_value() ? valid->data_ptr<bool>() + b * (slot + 1) : nullptr;
    for (int64_t head = 0; head < heads; ++head) {
      const int64_t g = head / (heads / kv_heads);
      const float* q = row + head * D;
      const float* keys = kc + (b * kv_heads + g) * cap * D;
      const float* values = vc + (b * kv_heads + g) * cap * D;
      float top = -INFINITY;
      for (int64_t t = 0; t <= slot; ++t) {
        if (ok && !ok[t]) { scores[t] = -INFINITY; continue; }
        float dot = 0.f;
        for (int64_t i = 0; i < D; ++i) dot += q[i] * keys[t * D + i];
        scores[t] = dot * scale;
        top = std::max(top, scores[t]);
      }
      float total = 0.f;
      for (int64_t t = 0; t <= slot; ++t) total += scores[t] = scores[t] == -INFINITY ? 0.f : std::exp(scores[t] - top);
      float* o = attn.data() + b * HQ + head * D;
      std::fill(o, o + D, 0.f);
      for (int64_t t = 0; t <= slot; ++t) {
        if (scores[t] == 0.f) continue;
        const float p = scores[t] / total;
        for (int64_t i = 0; i < D; ++i) o[i] += p * values[t * D + i];
      }
    }
  }
  linear_into(attn.data(), B, HQ, o_proj, W, scale_ptr(o_scale), delta.data());
  for (int64_t i = 0; i < B * W; ++i) x[i] += delta[i];
  // SwiGLU
  rms_norm(x, B, W, ffn_norm.data_ptr<float>(), float(eps), h.data());
  linear_into(h.data(), B, W, gate_up, 2 * hidden, scale_ptr(gate_up_scale), ffn.data());
  for (int64_t b = 0; b < B; ++b)
    for (int64_t i = 0; i < hidden; ++i) {
      const float g = ffn[b * 2 * hidden + i], u = ffn[b * 2 * hidden + hidden + i];
      act[b * hidden + i] = g / (1.f + std::exp(-g)) * u;
    }
  linear_into(act.data(), B, hidden, down, W, scale_ptr(down_scale), delta.data());
  for (int64_t i = 0; i < B * W; ++i) x[i] += delta[i];
  return out;
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("pack", &pack, "weight [N, K] int8 or fp32 -> the packed layout");
  m.def("linear", &linear, "x [M, K] fp32 @ packed weight (N rows, int8: packed scales) -> [M, N] fp32");
  m.attr("INT8_GROUP") = kGroup;
  m.def("block_step", &block_step, "one transformer block at one new position per row: x [B, W] -> [B, W]");
}
