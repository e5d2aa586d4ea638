#version 450
// The workbench's depth-only camera shader (fragment stage): one render target,
// "PositionSegmentation", camera-space position in millimetres and the actor id, as 16-bit integers
// (the format ManiSkill reads depth from). No lighting, no colour, no environment map: without those
// bindings the renderer builds no BRDF table or environment map for the camera, which is what made
// a process's first depth picture cost seconds on a CPU renderer.

layout(set = 0, binding = 0) uniform CameraBuffer {
  mat4 viewMatrix;
  mat4 projectionMatrix;
  mat4 viewMatrixInverse;
  mat4 projectionMatrixInverse;
  float width;
  float height;
} cameraBuffer;

layout(set = 1, binding = 0) uniform ObjectTransformBuffer {
  mat4 modelMatrix;
} objectTransformBuffer;

layout(set = 1, binding = 1) uniform ObjectDataBuffer {
  uvec4 segmentation;
  float transparency;
  int shadeFlat;
} objectDataBuffer;

// the material (its alpha decides what is drawn) and the scene set the renderer binds for every camera pack
layout(set = 2, binding = 0) uniform MaterialBuffer {
  vec4 emission;
  vec4 baseColor;
  float fresnel;
  float roughness;
  float metallic;
  float transmission;
  float ior;
  float transmissionRoughness;
  int textureMask;
  int padding1;
  vec4 textureTransforms[6];
} materialBuffer;

layout(set = 2, binding = 1) uniform sampler2D colorTexture;
layout(set = 2, binding = 2) uniform sampler2D roughnessTexture;
layout(set = 2, binding = 3) uniform sampler2D normalTexture;
layout(set = 2, binding = 4) uniform sampler2D metallicTexture;
layout(set = 2, binding = 5) uniform sampler2D emissionTexture;

struct PointLight {
  vec4 position;
  vec4 emission;
};

struct DirectionalLight {
  vec4 direction;
  vec4 emission;
};

struct SpotLight {
  vec4 position;
  vec4 direction;
  vec4 emission;
};

layout(set = 3, binding = 0) uniform SceneBuffer {
  vec4 ambientLight;
  DirectionalLight directionalLights[3];
  SpotLight spotLights[10];
  PointLight pointLights[10];
  SpotLight texturedLights[1];
} sceneBuffer;

layout(location = 0) in vec4 inPosition;
layout(location = 1) in vec2 inUV;
layout(location = 2) in flat uvec4 inSegmentation;

layout(location = 0) out ivec4 outPositionSegmentation;

void main() {
  // what the minimal pack leaves out of every picture: fully transparent fragments (a hidden
  // visual has transparency 1), the albedo's alpha read the same way
  float alpha;
  if ((materialBuffer.textureMask & 1) != 0) {
    alpha = texture(colorTexture, inUV * materialBuffer.textureTransforms[0].zw + materialBuffer.textureTransforms[0].xy).a;
  } else {
    alpha = materialBuffer.baseColor.a;
  }
  alpha *= (1.f - objectDataBuffer.transparency);
  if (alpha == 0) {
    discard;
  }
  // millimetres, truncated toward zero as the minimal pack does; the actor-level id in w
  outPositionSegmentation = ivec4(ivec3(inPosition * 1000), inSegmentation[1]);
}
