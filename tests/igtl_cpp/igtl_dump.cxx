// Connects to an OpenIGTLink server, receives N messages with the reference C++ library and
// prints what the library decodes from each, one line per message, numbers as the bits of
// their float32 values (hex) so that a test can compare them bit for bit; image pixels go to
// PREFIX<n>.raw. Used by tests/test_igtl_cpp.py against echovox's server.
//   igtl_dump HOST PORT N PREFIX
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "igtlClientSocket.h"
#include "igtlImageMessage.h"
#include "igtlMessageHeader.h"
#include "igtlStatusMessage.h"
#include "igtlStringMessage.h"
#include "igtlTransformMessage.h"

static void hexfloat(float f) {
  unsigned int u;
  std::memcpy(&u, &f, 4);
  std::printf("%08x", u);
}

static void hexbytes(const char* s, size_t n) {
  for (size_t i = 0; i < n; i++) std::printf("%02x", (unsigned char)s[i]);
}

template <class M>
static bool receive_body(igtl::ClientSocket* socket, typename M::Pointer& msg, igtl::MessageHeader::Pointer& header) {
  msg->SetMessageHeader(header);
  msg->AllocatePack();
  socket->Receive(msg->GetPackBodyPointer(), msg->GetPackBodySize());
  return (msg->Unpack(1) & igtl::MessageHeader::UNPACK_BODY) != 0;
}

int main(int argc, char* argv[]) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s HOST PORT N PREFIX\n", argv[0]);
    return 2;
  }
  igtl::ClientSocket::Pointer socket = igtl::ClientSocket::New();
  if (socket->ConnectToServer(argv[1], std::atoi(argv[2])) != 0) {
    std::fprintf(stderr, "cannot connect\n");
    return 3;
  }
  int n = std::atoi(argv[3]);
  igtl::MessageHeader::Pointer header = igtl::MessageHeader::New();
  for (int i = 0; i < n; i++) {
    header->InitPack();
    int r = socket->Receive(header->GetPackPointer(), header->GetPackSize());
    if (r != header->GetPackSize()) {
      std::printf("END received %d messages\n", i);
      return 1;
    }
    header->Unpack();
    unsigned int sec, frac;
    header->GetTimeStamp(&sec, &frac);
    std::printf("%s name=%s ts=%u:%u", header->GetDeviceType(), header->GetDeviceName(), sec, frac);
    std::string type = header->GetDeviceType();
    if (type == "TRANSFORM") {
      igtl::TransformMessage::Pointer m = igtl::TransformMessage::New();
      bool ok = receive_body<igtl::TransformMessage>(socket, m, header);
      igtl::Matrix4x4 mat;
      m->GetMatrix(mat);
      std::printf(" crc=%s m=", ok ? "ok" : "bad");
      for (int c = 0; c < 4; c++)
        for (int row = 0; row < 3; row++) hexfloat(mat[row][c]);
    } else if (type == "IMAGE") {
      igtl::ImageMessage::Pointer m = igtl::ImageMessage::New();
      bool ok = receive_body<igtl::ImageMessage>(socket, m, header);
      int size[3];
      float spacing[3], origin[3], normals[3][3];
      m->GetDimensions(size);
      m->GetSpacing(spacing);
      m->GetOrigin(origin);
      m->GetNormals(normals);
      std::printf(" crc=%s size=%d,%d,%d type=%d comps=%d endian=%d coord=%d spacing=", ok ? "ok" : "bad", size[0], size[1], size[2],
                  m->GetScalarType(), m->GetNumComponents(), m->GetEndian(), m->GetCoordinateSystem());
      for (int k = 0; k < 3; k++) hexfloat(spacing[k]);
      std::printf(" origin=");
      for (int k = 0; k < 3; k++) hexfloat(origin[k]);
      std::printf(" normals=");
      for (int a = 0; a < 3; a++)
        for (int k = 0; k < 3; k++) hexfloat(normals[a][k]);
      std::string path = std::string(argv[4]) + std::to_string(i) + ".raw";
      FILE* f = std::fopen(path.c_str(), "wb");
      std::fwrite(m->GetScalarPointer(), 1, m->GetImageSize(), f);
      std::fclose(f);
      std::printf(" pixels=%s", path.c_str());
    } else if (type == "STRING") {
      igtl::StringMessage::Pointer m = igtl::StringMessage::New();
      bool ok = receive_body<igtl::StringMessage>(socket, m, header);
      std::printf(" crc=%s encoding=%u text=", ok ? "ok" : "bad", (unsigned)m->GetEncoding());
      hexbytes(m->GetString(), std::strlen(m->GetString()));
    } else if (type == "STATUS") {
      igtl::StatusMessage::Pointer m = igtl::StatusMessage::New();
      bool ok = receive_body<igtl::StatusMessage>(socket, m, header);
      std::printf(" crc=%s code=%d subcode=%lld error=", ok ? "ok" : "bad", m->GetCode(), (long long)m->GetSubCode());
      hexbytes(m->GetErrorName(), std::strlen(m->GetErrorName()));
      std::printf(" text=");
      hexbytes(m->GetStatusString(), std::strlen(m->GetStatusString()));
    } else {
      socket->Skip(header->GetBodySizeToRead(), 0);
    }
    std::printf("\n");
    std::fflush(stdout);
  }
  socket->CloseSocket();
  return 0;
}
