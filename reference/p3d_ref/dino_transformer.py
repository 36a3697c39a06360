"""DINO's deformable transformer in plain PyTorch (CPU, grid_sample MSDeformAttn path), with the
released module names: MSDeformAttn, DeformableTransformerEncoderLayer, TransformerEncoder,
DeformableTransformerDecoderLayer, TransformerDecoder, DeformableTransformer (two_stage
'standard', embed_init_tgt, iterative refinement). Inference only: no DN, no dropout."""
import copy

import torch
import torch.nn as nn
import torch.nn.functional as F
from p3d_ref.attention import MSDeformAttn, gen_sineembed_for_position  # one reference for both areas


class MLP(nn.Module):
    """DINO's MLP: layers.0..n-1 Linear, ReLU between (not after the last)."""

    def __init__(self, input_dim, hidden_dim, output_dim, num_layers):
        super().__init__()
        self.num_layers = num_layers
        h = [hidden_dim] * (num_layers - 1)
        self.layers = nn.ModuleList(nn.Linear(n, k) for n, k in zip([input_dim] + h, h + [output_dim]))

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = F.relu(layer(x)) if i < self.num_layers - 1 else layer(x)
        return x


def inverse_sigmoid(x, eps=1e-3):
    x = x.clamp(min=0, max=1)
    x1 = x.clamp(min=eps)
    x2 = (1 - x).clamp(min=eps)
    return torch.log(x1 / x2)


class DeformableTransformerEncoderLayer(nn.Module):
    def __init__(self, d_model, d_ffn, n_levels, n_heads, n_points):
        super().__init__()
        self.self_attn = MSDeformAttn(d_model, n_levels, n_heads, n_points)
        self.norm1 = nn.LayerNorm(d_model)
        self.linear1 = nn.Linear(d_model, d_ffn)
        self.linear2 = nn.Linear(d_ffn, d_model)
        self.norm2 = nn.LayerNorm(d_model)

    def forward(self, src, pos, reference_points, spatial_shapes, level_start_index, key_padding_mask=None):
        src2 = self.self_attn(src + pos, reference_points, src, spatial_shapes, level_start_index, key_padding_mask)
        src = self.norm1(src + src2)
        src2 = self.linear2(F.relu(self.linear1(src)))
        return self.norm2(src + src2)


class TransformerEncoder(nn.Module):
    def __init__(self, layer, num_layers):
        super().__init__()
        self.layers = nn.ModuleList(copy.deepcopy(layer) for _ in range(num_layers))

    @staticmethod
    def get_reference_points(spatial_shapes, valid_ratios):
        refs = []
        for lvl, (H_, W_) in enumerate(spatial_shapes):
            ref_y, ref_x = torch.meshgrid(torch.linspace(0.5, H_ - 0.5, H_, dtype=torch.float32),
                                          torch.linspace(0.5, W_ - 0.5, W_, dtype=torch.float32), indexing="ij")
            ref_y = ref_y.reshape(-1)[None] / (valid_ratios[:, None, lvl, 1] * H_)
            ref_x = ref_x.reshape(-1)[None] / (valid_ratios[:, None, lvl, 0] * W_)
            refs.append(torch.stack((ref_x, ref_y), -1))
        reference_points = torch.cat(refs, 1)
        return reference_points[:, :, None] * valid_ratios[:, None]

    def forward(self, src, pos, spatial_shapes, level_start_index, valid_ratios, key_padding_mask):
        out = src
        ref = self.get_reference_points(spatial_shapes, valid_ratios)
        for layer in self.layers:
            out = layer(out, pos, ref, spatial_shapes, level_start_index, key_padding_mask)
        return out


class DeformableTransformerDecoderLayer(nn.Module):
    def __init__(self, d_model, d_ffn, n_levels, n_heads, n_points):
        super().__init__()
        self.cross_attn = MSDeformAttn(d_model, n_levels, n_heads, n_points)
        self.norm1 = nn.LayerNorm(d_model)
        self.self_attn = nn.MultiheadAttention(d_model, n_heads, dropout=0.0)
        self.norm2 = nn.LayerNorm(d_model)
        self.linear1 = nn.Linear(d_model, d_ffn)
        self.linear2 = nn.Linear(d_ffn, d_model)
        self.norm3 = nn.LayerNorm(d_model)

    def forward(self, tgt, query_pos, reference_points, memory, memory_key_padding_mask, level_start_index,
                spatial_shapes):
        # module_seq ['sa', 'ca', 'ffn']; tgt (nq, bs, d), memory (hw, bs, d)
        q = k = tgt + query_pos
        tgt = self.norm2(tgt + self.self_attn(q, k, tgt)[0])
        tgt2 = self.cross_attn((tgt + query_pos).transpose(0, 1), reference_points.transpose(0, 1).contiguous(),
                               memory.transpose(0, 1), spatial_shapes, level_start_index,
                               memory_key_padding_mask).transpose(0, 1)
        tgt = self.norm1(tgt + tgt2)
        tgt2 = self.linear2(F.relu(self.linear1(tgt)))
        return self.norm3(tgt + tgt2)


class TransformerDecoder(nn.Module):
    def __init__(self, layer, num_layers, d_model):
        super().__init__()
        self.layers = nn.ModuleList(copy.deepcopy(layer) for _ in range(num_layers))
        self.norm = nn.LayerNorm(d_model)
        self.d_model = d_model
        self.ref_point_head = MLP(2 * d_model, d_model, d_model, 2)  # query_dim 4 -> 4 * d/2
        self.bbox_embed = None   # set by DINO (shared list); also appear in the state dict here
        self.class_embed = None

    def forward(self, tgt, memory, memory_key_padding_mask, pos, refpoints_unsigmoid, level_start_index,
                spatial_shapes, valid_ratios, taps=None):
        output = tgt
        intermediate = []
        reference_points = refpoints_unsigmoid.sigmoid()
        ref_points = [reference_points]
        for layer_id, layer in enumerate(self.layers):
            reference_points_input = reference_points[:, :, None] * torch.cat([valid_ratios, valid_ratios], -1)[None, :]
            query_sine_embed = gen_sineembed_for_position(reference_points_input[:, :, 0, :], self.d_model // 2)
            query_pos = self.ref_point_head(query_sine_embed)
            output = layer(output, query_pos, reference_points_input, memory, memory_key_padding_mask,
                           level_start_index, spatial_shapes)
            reference_before_sigmoid = inverse_sigmoid(reference_points)
            delta_unsig = self.bbox_embed[layer_id](output)
            new_reference_points = (delta_unsig + reference_before_sigmoid).sigmoid()
            reference_points = new_reference_points.detach()
            ref_points.append(new_reference_points)
            intermediate.append(self.norm(output))
            if taps is not None:
                taps[f"dec{layer_id}_tgt"] = output.transpose(0, 1)
        return [x.transpose(0, 1) for x in intermediate], [r.transpose(0, 1) for r in ref_points]


def gen_encoder_output_proposals(memory, memory_padding_mask, spatial_shapes):
    N_, S_, C_ = memory.shape
    proposals = []
    _cur = 0
    for lvl, (H_, W_) in enumerate(spatial_shapes):
        H_, W_ = int(H_), int(W_)
        mask_flatten_ = memory_padding_mask[:, _cur:(_cur + H_ * W_)].view(N_, H_, W_, 1)
        valid_H = torch.sum(~mask_flatten_[:, :, 0, 0], 1)
        valid_W = torch.sum(~mask_flatten_[:, 0, :, 0], 1)
        grid_y, grid_x = torch.meshgrid(torch.linspace(0, H_ - 1, H_, dtype=torch.float32),
                                        torch.linspace(0, W_ - 1, W_, dtype=torch.float32), indexing="ij")
        grid = torch.cat([grid_x.unsqueeze(-1), grid_y.unsqueeze(-1)], -1)
        scale = torch.cat([valid_W.unsqueeze(-1), valid_H.unsqueeze(-1)], 1).view(N_, 1, 1, 2)
        grid = (grid.unsqueeze(0).expand(N_, -1, -1, -1) + 0.5) / scale
        wh = torch.ones_like(grid) * 0.05 * (2.0 ** lvl)
        proposals.append(torch.cat((grid, wh), -1).view(N_, -1, 4))
        _cur += H_ * W_
    output_proposals = torch.cat(proposals, 1)
    valid = ((output_proposals > 0.01) & (output_proposals < 0.99)).all(-1, keepdim=True)
    output_proposals = torch.log(output_proposals / (1 - output_proposals))
    output_proposals = output_proposals.masked_fill(memory_padding_mask.unsqueeze(-1), float("inf"))
    output_proposals = output_proposals.masked_fill(~valid, float("inf"))
    output_memory = memory.masked_fill(memory_padding_mask.unsqueeze(-1), float(0))
    output_memory = output_memory.masked_fill(~valid, float(0))
    return output_memory, output_proposals


class DeformableTransformer(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        d, L, M = cfg["d_model"], cfg["num_levels"], cfg["nheads"]
        self.d_model, self.num_queries, self.num_feature_levels = d, cfg["num_queries"], L
        enc_layer = DeformableTransformerEncoderLayer(d, cfg["dim_feedforward"], L, M, cfg["enc_points"])
        self.encoder = TransformerEncoder(enc_layer, cfg["enc_layers"])
        dec_layer = DeformableTransformerDecoderLayer(d, cfg["dim_feedforward"], L, M, cfg["dec_points"])
        self.decoder = TransformerDecoder(dec_layer, cfg["dec_layers"], d)
        self.level_embed = nn.Parameter(torch.randn(L, d))
        self.tgt_embed = nn.Embedding(self.num_queries, d)
        self.enc_output = nn.Linear(d, d)
        self.enc_output_norm = nn.LayerNorm(d)
        self.enc_out_class_embed = None  # set by DINO (separate copies of the heads)
        self.enc_out_bbox_embed = None

    @staticmethod
    def get_valid_ratio(mask):
        _, H, W = mask.shape
        valid_H = torch.sum(~mask[:, :, 0], 1)
        valid_W = torch.sum(~mask[:, 0, :], 1)
        return torch.stack([valid_W.float() / W, valid_H.float() / H], -1)

    def forward(self, srcs, masks, pos_embeds, taps=None):
        src_flatten, mask_flatten, lvl_pos_embed_flatten, spatial_shapes = [], [], [], []
        for lvl, (src, mask, pos_embed) in enumerate(zip(srcs, masks, pos_embeds)):
            bs, c, h, w = src.shape
            spatial_shapes.append((h, w))
            src_flatten.append(src.flatten(2).transpose(1, 2))
            mask_flatten.append(mask.flatten(1))
            lvl_pos_embed_flatten.append(pos_embed.flatten(2).transpose(1, 2) + self.level_embed[lvl].view(1, 1, -1))
        src_flatten = torch.cat(src_flatten, 1)
        mask_flatten = torch.cat(mask_flatten, 1)
        lvl_pos_embed_flatten = torch.cat(lvl_pos_embed_flatten, 1)
        spatial_shapes = torch.as_tensor(spatial_shapes, dtype=torch.long)
        level_start_index = torch.cat((spatial_shapes.new_zeros((1,)), spatial_shapes.prod(1).cumsum(0)[:-1]))
        valid_ratios = torch.stack([self.get_valid_ratio(m) for m in masks], 1)

        memory = self.encoder(src_flatten, lvl_pos_embed_flatten, spatial_shapes, level_start_index, valid_ratios,
                              mask_flatten)
        output_memory, output_proposals = gen_encoder_output_proposals(memory, mask_flatten, spatial_shapes)
        output_memory = self.enc_output_norm(self.enc_output(output_memory))
        enc_class = self.enc_out_class_embed(output_memory)
        enc_coord = self.enc_out_bbox_embed(output_memory) + output_proposals
        topk_proposals = torch.topk(enc_class.max(-1)[0], self.num_queries, dim=1)[1]
        refpoint_embed = torch.gather(enc_coord, 1, topk_proposals.unsqueeze(-1).repeat(1, 1, 4)).detach()
        bs = memory.shape[0]
        tgt = self.tgt_embed.weight[:, None, :].repeat(1, bs, 1).transpose(0, 1)
        if taps is not None:
            taps["memory"] = memory
            taps["lvl_pos"] = lvl_pos_embed_flatten
            taps["enc_class_max"] = enc_class.max(-1)[0]
            taps["topk_idx"] = topk_proposals
            taps["query_ref_unsig"] = refpoint_embed
        hs, references = self.decoder(tgt.transpose(0, 1), memory.transpose(0, 1), mask_flatten,
                                      lvl_pos_embed_flatten.transpose(0, 1), refpoint_embed.transpose(0, 1),
                                      level_start_index, spatial_shapes, valid_ratios, taps)
        return hs, references
