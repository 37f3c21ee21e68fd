#include "RsmtCharacterComponent.h"

#include "Components/SkeletalMeshComponent.h"
#include "Engine/SkeletalMesh.h"
#include "Engine/World.h"
#include "GameFramework/Actor.h"
#include "Misc/ScopeLock.h"
#include "ReferenceSkeleton.h"
#include "RsmtSubsystem.h"

DEFINE_LOG_CATEGORY_STATIC(LogRsmtCharacter, Log, All);

static rsmt::ue::Vec3 ToRsmt(const FVector& V) { return {float(V.X), float(V.Y), float(V.Z)}; }
static rsmt::ue::Quat ToRsmt(const FQuat& Q) { return {float(Q.X), float(Q.Y), float(Q.Z), float(Q.W)}; }
static FVector ToUE(const rsmt::ue::Vec3& V) { return FVector(V.x, V.y, V.z); }
static FQuat ToUE(const rsmt::ue::Quat& Q) { return FQuat(Q.x, Q.y, Q.z, Q.w); }

URsmtCharacterComponent::URsmtCharacterComponent()
{
	PrimaryComponentTick.bCanEverTick = true;
	PrimaryComponentTick.TickGroup = TG_PrePhysics;
}

FTransform URsmtCharacterComponent::MeshInActor() const
{
	return Mesh->GetComponentTransform().GetRelativeTransform(GetOwner()->GetActorTransform());
}

bool URsmtCharacterComponent::BuildRig(rsmt::Rig& Rig) const
{
	const USkeletalMesh* Asset = Mesh ? Mesh->GetSkeletalMeshAsset() : nullptr;
	if (!Asset)
	{
		return false;
	}
	const FReferenceSkeleton& Ref = Asset->GetRefSkeleton();
	const TArray<FTransform>& Rest = Ref.GetRefBonePose();
	// Bones without a parent are given relative to the actor (the mesh's yaw, usually -90°, and
	// its height offset included), as the retarget map expects.
	const FTransform MeshRelative = MeshInActor();
	Rig.convention = RSMT_CONVENTION_UNREAL;
	for (int32 i = 0; i < Ref.GetNum(); i++)
	{
		rsmt::RigBone B;
		B.name = TCHAR_TO_UTF8(*Ref.GetBoneName(i).ToString());
		B.parent = Ref.GetParentIndex(i);
		const FTransform T = B.parent < 0 ? Rest[i] * MeshRelative : Rest[i];
		const FQuat Q = T.GetRotation();
		const FVector P = T.GetTranslation();
		B.rest_rotation = {{float(Q.X), float(Q.Y), float(Q.Z), float(Q.W)}};
		B.rest_offset = {{float(P.X), float(P.Y), float(P.Z)}};
		Rig.bones.push_back(B);
	}
	for (const FRsmtBonePair& P : Pairs)
	{
		Rig.pairs.emplace_back(TCHAR_TO_UTF8(*P.ModelJoint), TCHAR_TO_UTF8(*P.Bone.ToString()));
	}
	Rig.reference = static_cast<uint32_t>(RestReference);
	return true;
}

void URsmtCharacterComponent::BeginPlay()
{
	Super::BeginPlay();
	UWorld* W = GetWorld();
	World = W ? W->GetSubsystem<URsmtSubsystem>() : nullptr;
	Mesh = GetOwner()->FindComponentByClass<USkeletalMeshComponent>();
	if (!World || !Mesh)
	{
		UE_LOG(LogRsmtCharacter, Error, TEXT("rsmt: %s needs a game world and a skeletal mesh"), *GetOwner()->GetName());
		return;
	}
	// The mesh evaluates its animation (the anim node's PreUpdate snapshot) after this tick.
	Mesh->AddTickPrerequisiteComponent(this);
	World->WhenModelReady(this);
}

void URsmtCharacterComponent::StartCharacter()
{
	const rsmt::Model* Model = World ? World->GetModel() : nullptr;
	rsmt::Rig Rig;
	if (!Model || !Mesh || !BuildRig(Rig))
	{
		UE_LOG(LogRsmtCharacter, Error, TEXT("rsmt: %s needs a loaded model and a skeletal mesh"), *GetOwner()->GetName());
		return;
	}
	rsmt::Result<rsmt::Retarget> R = Model->create_retarget(Rig);
	if (!R)
	{
		UE_LOG(LogRsmtCharacter, Error, TEXT("rsmt: %s: %s"), *GetOwner()->GetName(), UTF8_TO_TCHAR(R.error().message().c_str()));
		return;
	}
	Retarget = MoveTemp(R).value();
	rsmt_character_desc Desc = rsmt::character_desc_default();
	Desc.seed = uint64(Seed);
	Desc.convention = RSMT_CONVENTION_UNREAL;
	Desc.retarget = Retarget.id();
	const std::string Start = TCHAR_TO_UTF8(*StartClip);
	Desc.start_name = Start.empty() ? nullptr : Start.c_str();
	rsmt::Result<rsmt::Character> C = Model->create_character(Desc);
	if (!C)
	{
		UE_LOG(LogRsmtCharacter, Error, TEXT("rsmt: %s: %s"), *GetOwner()->GetName(), UTF8_TO_TCHAR(C.error().message().c_str()));
		return;
	}
	Character = MoveTemp(C).value();
	if (!Style.IsEmpty())
	{
		SetStyle(Style);
	}
	{
		FScopeLock L(&Lock);
		const FReferenceSkeleton& Ref = Mesh->GetSkeletalMeshAsset()->GetRefSkeleton();
		Shared.Parents.SetNum(Ref.GetNum());
		Shared.Driven.SetNum(Ref.GetNum());
		for (int32 i = 0; i < Ref.GetNum(); i++)
		{
			Shared.Parents[i] = Ref.GetParentIndex(i);
			rsmt::Result<int32_t> J = Retarget.bone_joint(uint32(i));
			Shared.Driven[i] = J && J.value() >= 0;
		}
		Shared.Hips = int32(Retarget.info().hips_bone);
		Shared.MeshRelative = MeshInActor();
	}
	World->Join(this, Character);
}

void URsmtCharacterComponent::TickComponent(float DeltaTime, ELevelTick TickType, FActorComponentTickFunction* ThisTickFunction)
{
	Super::TickComponent(DeltaTime, TickType, ThisTickFunction);
	if (!World || !Character || !World->GetCharacters().sample(Character.id(), Pose))
	{
		return;
	}
	AActor* Owner = GetOwner();
	if (!bAligned)
	{
		Frame = rsmt::ue::RootFrame::align(ToRsmt(Owner->GetActorLocation()), ToRsmt(Owner->GetActorQuat()),
			rsmt::ue::root_position(Pose.data()), rsmt::ue::root_rotation(Pose.data()));
		bAligned = true;
	}
	if (bApplyRootMotion)
	{
		const FVector P = ToUE(Frame.to_engine(rsmt::ue::root_position(Pose.data())));
		const FQuat Q = ToUE(rsmt::ue::normalized(Frame.to_engine(rsmt::ue::root_rotation(Pose.data()))));
		Owner->SetActorLocationAndRotation(P, Q);
	}
	const FTransform MeshRelative = MeshInActor();
	FScopeLock L(&Lock);
	Shared.Pose = Pose;
	Shared.MeshRelative = MeshRelative;
	Shared.bValid = true;
}

bool URsmtCharacterComponent::MoveTo(FVector WorldLocation, float WorldYawDegrees, float Seconds)
{
	std::vector<float> Target;
	if (!World || !Character || !World->GetCharacters().latest(Character.id(), Target))
	{
		return false;
	}
	rsmt::ue::Vec3 P = Frame.from_engine(ToRsmt(WorldLocation));
	P.z = rsmt::ue::root_position(Target.data()).z;
	const rsmt::ue::Quat Q = Frame.from_engine(rsmt::ue::yaw(FMath::DegreesToRadians(WorldYawDegrees)));
	rsmt::ue::set_root(Target.data(), P, Q);
	rsmt::Target T;
	T.pose = Target;
	T.seconds = Seconds;
	rsmt::Result<void> R = Character.set_target(T);
	if (!R)
	{
		UE_LOG(LogRsmtCharacter, Warning, TEXT("rsmt: MoveTo: %s"), UTF8_TO_TCHAR(R.error().message().c_str()));
	}
	return bool(R);
}

bool URsmtCharacterComponent::SetStyle(const FString& StyleName)
{
	const rsmt::Model* Model = World ? World->GetModel() : nullptr;
	if (!Model || !Character)
	{
		return false;
	}
	rsmt::Result<rsmt::Style> S = Model->builtin_style(TCHAR_TO_UTF8(*StyleName));
	rsmt::Result<void> R = S ? Character.set_style(S.value()) : rsmt::Result<void>(S.error());
	if (!R)
	{
		UE_LOG(LogRsmtCharacter, Warning, TEXT("rsmt: SetStyle %s: %s"), *StyleName, UTF8_TO_TCHAR(R.error().message().c_str()));
	}
	return bool(R);
}

void URsmtCharacterComponent::Snapshot(FRsmtPoseSnapshot& Out) const
{
	FScopeLock L(&Lock);
	Out = Shared;
}

void URsmtCharacterComponent::Detach()
{
	if (IsValid(Mesh))
	{
		Mesh->RemoveTickPrerequisiteComponent(this);
	}
	if (World)
	{
		World->Leave(this, Character.id());
	}
	Character.reset();
	Retarget.reset();
	World = nullptr;
	FScopeLock L(&Lock);
	Shared.bValid = false;
}

void URsmtCharacterComponent::EndPlay(const EEndPlayReason::Type Reason)
{
	Detach();
	Super::EndPlay(Reason);
}
