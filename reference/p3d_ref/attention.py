"""Reference (pure PyTorch, CPU) for the attention area: the semantics the C++ layers in
layers/{norm,activations,attention,deform_attn,pos_embed}.h must reproduce.

Module and parameter names follow the released code so that state dicts load unchanged:
  * MSDeformAttn            DINO / Deformable-DETR models/*/ops/modules/ms_deform_attn.py, with the
                            CPU path ms_deform_attn_core_pytorch (F.grid_sample, align_corners=False)
  * PositionEmbeddingSineHW DINO models/dino/position_encoding.py (temperature 20, no offset)
  * PositionEmbeddingSine   Deformable-DETR models/position_encoding.py (10000, -0.5 offset)
  * gen_sineembed_for_position  DINO models/dino/utils.py (order y, x, w, h)
  * PositionEmbeddingRandom SAM modeling/prompt_encoder.py (frozen Gaussian matrix buffer)
  * SamAttention            SAM modeling/transformer.py `Attention` (q/k/v/out_proj, downsample)
nn.MultiheadAttention, nn.LayerNorm, nn.GroupNorm, F.softmax, F.relu and F.gelu are PyTorch's own."""
import math

import torch
import torch.nn as nn
import torch.nn.functional as F


def ms_deform_attn_core_pytorch(value, value_spatial_shapes, sampling_locations, attention_weights):
    """value (N, S, M, D); spatial shapes (L, 2) as (H, W); sampling_locations (N, Lq, M, L, P, 2)
    in [0, 1] (x, y); attention_weights (N, Lq, M, L, P) -> (N, Lq, M*D)."""
    N_, S_, M_, D_ = value.shape
    _, Lq_, M_, L_, P_, _ = sampling_locations.shape
    value_list = value.split([int(H_) * int(W_) for H_, W_ in value_spatial_shapes], dim=1)
    sampling_grids = 2 * sampling_locations - 1
    sampling_value_list = []
    for lid_, (H_, W_) in enumerate(value_spatial_shapes):
        H_, W_ = int(H_), int(W_)
        value_l_ = value_list[lid_].flatten(2).transpose(1, 2).reshape(N_ * M_, D_, H_, W_)
        sampling_grid_l_ = sampling_grids[:, :, :, lid_].transpose(1, 2).flatten(0, 1)
        sampling_value_l_ = F.grid_sample(value_l_, sampling_grid_l_, mode="bilinear", padding_mode="zeros",
                                          align_corners=False)
        sampling_value_list.append(sampling_value_l_)
    attention_weights = attention_weights.transpose(1, 2).reshape(N_ * M_, 1, Lq_, L_ * P_)
    output = (torch.stack(sampling_value_list, dim=-2).flatten(-2) * attention_weights).sum(-1).view(N_, M_ * D_, Lq_)
    return output.transpose(1, 2).contiguous()


class MSDeformAttn(nn.Module):
    def __init__(self, d_model=256, n_levels=4, n_heads=8, n_points=4):
        super().__init__()
        assert d_model % n_heads == 0
        self.d_model, self.n_levels, self.n_heads, self.n_points = d_model, n_levels, n_heads, n_points
        self.sampling_offsets = nn.Linear(d_model, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(d_model, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(d_model, d_model)
        self.output_proj = nn.Linear(d_model, d_model)

    def forward(self, query, reference_points, input_flatten, input_spatial_shapes, input_level_start_index=None,
                input_padding_mask=None, taps=None):
        N, Len_q, _ = query.shape
        N, Len_in, _ = input_flatten.shape
        assert int((input_spatial_shapes[:, 0] * input_spatial_shapes[:, 1]).sum()) == Len_in
        value = self.value_proj(input_flatten)
        if input_padding_mask is not None:
            value = value.masked_fill(input_padding_mask[..., None], float(0))
        value = value.view(N, Len_in, self.n_heads, self.d_model // self.n_heads)
        sampling_offsets = self.sampling_offsets(query).view(N, Len_q, self.n_heads, self.n_levels, self.n_points, 2)
        attention_weights = self.attention_weights(query).view(N, Len_q, self.n_heads, self.n_levels * self.n_points)
        attention_weights = F.softmax(attention_weights, -1).view(N, Len_q, self.n_heads, self.n_levels, self.n_points)
        if reference_points.shape[-1] == 2:
            offset_normalizer = torch.stack([input_spatial_shapes[..., 1], input_spatial_shapes[..., 0]], -1)
            sampling_locations = reference_points[:, :, None, :, None, :] \
                + sampling_offsets / offset_normalizer[None, None, None, :, None, :]
        elif reference_points.shape[-1] == 4:
            sampling_locations = reference_points[:, :, None, :, None, :2] \
                + sampling_offsets / self.n_points * reference_points[:, :, None, :, None, 2:] * 0.5
        else:
            raise ValueError(f"Last dim of reference_points must be 2 or 4, but get {reference_points.shape[-1]}")
        output = ms_deform_attn_core_pytorch(value, input_spatial_shapes, sampling_locations, attention_weights)
        if taps is not None:
            taps["value"] = value.flatten(2)
            taps["core"] = output
            taps["locations"] = sampling_locations
        return self.output_proj(output)


def _sine_from_embeds(y_embed, x_embed, num_pos_feats, temperature_h, temperature_w):
    dim_tx = torch.arange(num_pos_feats, dtype=torch.float32, device=x_embed.device)
    dim_tx = temperature_w ** (2 * (dim_tx // 2) / num_pos_feats)
    pos_x = x_embed[:, :, :, None] / dim_tx
    dim_ty = torch.arange(num_pos_feats, dtype=torch.float32, device=x_embed.device)
    dim_ty = temperature_h ** (2 * (dim_ty // 2) / num_pos_feats)
    pos_y = y_embed[:, :, :, None] / dim_ty
    pos_x = torch.stack((pos_x[:, :, :, 0::2].sin(), pos_x[:, :, :, 1::2].cos()), dim=4).flatten(3)
    pos_y = torch.stack((pos_y[:, :, :, 0::2].sin(), pos_y[:, :, :, 1::2].cos()), dim=4).flatten(3)
    return torch.cat((pos_y, pos_x), dim=3).permute(0, 3, 1, 2)


class PositionEmbeddingSineHW(nn.Module):
    """DINO: mask (B, H, W) bool, True = padding -> (B, 2F, H, W). offset: subtracted from the
    cumulative counts before normalising (0 for DINO, 0.5 for Deformable-DETR)."""

    def __init__(self, num_pos_feats=128, temperatureH=20, temperatureW=20, normalize=True, scale=2 * math.pi,
                 offset=0.0):
        super().__init__()
        self.num_pos_feats, self.temperatureH, self.temperatureW = num_pos_feats, temperatureH, temperatureW
        self.normalize, self.scale, self.offset = normalize, scale, offset

    def forward(self, mask):
        not_mask = ~mask
        y_embed = not_mask.cumsum(1, dtype=torch.float32)
        x_embed = not_mask.cumsum(2, dtype=torch.float32)
        if self.normalize:
            eps = 1e-6
            y_embed = (y_embed - self.offset) / (y_embed[:, -1:, :] + eps) * self.scale
            x_embed = (x_embed - self.offset) / (x_embed[:, :, -1:] + eps) * self.scale
        return _sine_from_embeds(y_embed, x_embed, self.num_pos_feats, self.temperatureH, self.temperatureW)


class PositionEmbeddingSine(PositionEmbeddingSineHW):
    """Deformable-DETR: as above with temperature 10000 and the -0.5 offset."""

    def __init__(self, num_pos_feats=128, temperature=10000, normalize=True, scale=2 * math.pi):
        super().__init__(num_pos_feats, temperature, temperature, normalize, scale, offset=0.5)
        self.temperature = temperature


def gen_sineembed_for_position(pos_tensor, num_feats=128):
    """DINO: pos (Q, B, 2|4) in [0, 1] -> (Q, B, num_feats * (2|4)), blocks (y, x[, w, h]); T = 10000.
    The released code hard-codes num_feats = 128 (= d_model / 2 at d_model 256)."""
    scale = 2 * math.pi
    dim_t = torch.arange(num_feats, dtype=torch.float32, device=pos_tensor.device)
    dim_t = 10000 ** (2 * (dim_t // 2) / num_feats)

    def one(c):
        e = pos_tensor[:, :, c] * scale
        p = e[:, :, None] / dim_t
        return torch.stack((p[:, :, 0::2].sin(), p[:, :, 1::2].cos()), dim=3).flatten(2)

    pos_x, pos_y = one(0), one(1)
    if pos_tensor.size(-1) == 2:
        return torch.cat((pos_y, pos_x), dim=2)
    if pos_tensor.size(-1) == 4:
        return torch.cat((pos_y, pos_x, one(2), one(3)), dim=2)
    raise ValueError(f"Unknown pos_tensor shape(-1):{pos_tensor.size(-1)}")


def fourier_features(coords, gaussian):
    """SAM _pe_encoding: coords (..., 2) (x, y) in [0, 1], gaussian (2, F) ->
    [sin 2pi(2c-1)G | cos 2pi(2c-1)G] (..., 2F): all sines, then all cosines."""
    coords = 2 * coords - 1
    coords = coords @ gaussian
    coords = 2 * math.pi * coords
    return torch.cat([torch.sin(coords), torch.cos(coords)], dim=-1)


def pixel_centre_grid(h, w, dtype=torch.float32):
    """SAM's dense grid: (h, w, 2) with (x, y) = ((j + 0.5) / w, (i + 0.5) / h)."""
    grid = torch.ones((h, w), dtype=dtype)
    y_embed = grid.cumsum(dim=0) - 0.5
    x_embed = grid.cumsum(dim=1) - 0.5
    y_embed = y_embed / h
    x_embed = x_embed / w
    return torch.stack([x_embed, y_embed], dim=-1)


class PositionEmbeddingRandom(nn.Module):
    """SAM: random spatial frequencies; the buffer is stored in checkpoints."""

    def __init__(self, num_pos_feats=64, scale=None):
        super().__init__()
        if scale is None or scale <= 0.0:
            scale = 1.0
        self.register_buffer("positional_encoding_gaussian_matrix", scale * torch.randn((2, num_pos_feats)))

    def _pe_encoding(self, coords):
        return fourier_features(coords, self.positional_encoding_gaussian_matrix)

    def forward(self, size):
        h, w = size
        pe = self._pe_encoding(pixel_centre_grid(h, w, self.positional_encoding_gaussian_matrix.dtype))
        return pe.permute(2, 0, 1)  # C x H x W

    def forward_with_coords(self, coords_input, image_size):
        coords = coords_input.clone()
        coords[:, :, 0] = coords[:, :, 0] / image_size[1]
        coords[:, :, 1] = coords[:, :, 1] / image_size[0]
        return self._pe_encoding(coords.to(torch.float))


class SamAttention(nn.Module):
    """SAM's transformer.Attention: downscaled q/k/v projections, heads, out_proj."""

    def __init__(self, embedding_dim, num_heads, downsample_rate=1):
        super().__init__()
        self.embedding_dim = embedding_dim
        self.internal_dim = embedding_dim // downsample_rate
        self.num_heads = num_heads
        assert self.internal_dim % num_heads == 0, "num_heads must divide embedding_dim."
        self.q_proj = nn.Linear(embedding_dim, self.internal_dim)
        self.k_proj = nn.Linear(embedding_dim, self.internal_dim)
        self.v_proj = nn.Linear(embedding_dim, self.internal_dim)
        self.out_proj = nn.Linear(self.internal_dim, embedding_dim)

    def _separate_heads(self, x, num_heads):
        b, n, c = x.shape
        x = x.reshape(b, n, num_heads, c // num_heads)
        return x.transpose(1, 2)

    def _recombine_heads(self, x):
        b, n_heads, n_tokens, c_per_head = x.shape
        x = x.transpose(1, 2)
        return x.reshape(b, n_tokens, n_heads * c_per_head)

    def forward(self, q, k, v, key_padding_mask=None):
        """key_padding_mask (B, Lk) bool, True = padding: an extension of SAM's Attention (which
        has no masks), applied like nn.MultiheadAttention's (-inf before the softmax)."""
        q = self._separate_heads(self.q_proj(q), self.num_heads)
        k = self._separate_heads(self.k_proj(k), self.num_heads)
        v = self._separate_heads(self.v_proj(v), self.num_heads)
        _, _, _, c_per_head = q.shape
        attn = q @ k.permute(0, 1, 3, 2)
        attn = attn / math.sqrt(c_per_head)
        if key_padding_mask is not None:
            attn = attn.masked_fill(key_padding_mask[:, None, None, :], float("-inf"))
        attn = torch.softmax(attn, dim=-1)
        out = attn @ v
        out = self._recombine_heads(out)
        return self.out_proj(out)
